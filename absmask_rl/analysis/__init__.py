"""What reads a finished (or interrupted) run: a job rebuilt from its checkpoint with the training
builders (:mod:`~absmask_rl.analysis.saved_runs`) and the distractor-shift probe
(:mod:`~absmask_rl.analysis.probe`). Entry point: ``evaluate.py``."""
