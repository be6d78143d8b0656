"""The run lifecycle: one job from its config to its run directories.

:mod:`~absmask_rl.run.train` builds the experiment (envs, masks, agent, replay, records, loggers)
from the config and runs the loop; around it, the config checks (:mod:`~absmask_rl.run.config`),
seeding (:mod:`~absmask_rl.run.seeding`), the job directory's pre-checks, lock, atomic files and
signals (:mod:`~absmask_rl.run.jobs`), checkpoints and resume (:mod:`~absmask_rl.run.checkpoint`)
and the per-seed records and loggers (:mod:`~absmask_rl.run.records`).
Nothing below this package (envs, modules, algos, loops, evaluation) imports
it: a loop is handed its :class:`~absmask_rl.run.monitor.TrainingMonitor`.
"""
