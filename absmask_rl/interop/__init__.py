"""The benchmark for code outside this stack: :mod:`~absmask_rl.interop.gymnasium_env` is the
Gymnasium environment ``absmask_rl/Distracted-v0`` (registered when :mod:`absmask_rl` is
imported). ``run.py``'s task and distractor presets read without Hydra are
:func:`absmask_rl.envs.tasks.task_spec` and
:func:`absmask_rl.envs.distractors.family.distractor_family`."""
