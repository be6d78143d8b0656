"""The evaluation protocol (§5.1): deterministic episodes on an env with its own distractors
(:mod:`~absmask_rl.evaluation.evaluator`) and videos of them (:mod:`~absmask_rl.evaluation.video`).
Used during training by the run's monitor and after it by ``evaluate.py``."""
