"""The evaluation protocol (§5.1): deterministic episodes on an env with its own distractors
and videos of them (:mod:`~absmask_rl.evaluation.evaluator`).
Used during training by the run's monitor and after it by ``evaluate.py``."""
