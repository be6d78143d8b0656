"""The run lifecycle: one job from its config to its run directories.

:mod:`~absmask_rl.run.train` builds the experiment (envs, masks, agent, replay, records, loggers)
from the config and runs the loop; around it, the config checks (:mod:`~absmask_rl.run.config`),
seeding, the job lock, checkpoints (:mod:`~absmask_rl.run.checkpoint`,
:mod:`~absmask_rl.run.experiment_state`), resume planning, signal handling and the per-seed
records and loggers. Nothing below this package (envs, modules, algos, loops, evaluation) imports
it: a loop is handed its :class:`~absmask_rl.run.monitor.TrainingMonitor`.
"""
