"""What reads finished runs: the report of a sweep (``report.py``: the paper's figures and tables
from run directories, :mod:`~absmask_rl.report.build`), the tuning table
(:mod:`~absmask_rl.report.tuning`), and for ``evaluate.py`` a job rebuilt from its checkpoint with
the training builders (:mod:`~absmask_rl.report.saved_runs`) and the distractor-shift probe
(:mod:`~absmask_rl.report.probe`)."""
