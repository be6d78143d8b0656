"""The benchmark for code outside this stack: :mod:`~absmask_rl.interop.gymnasium_env` is the
Gymnasium environment ``absmask_rl/Distracted-v0`` (registered when :mod:`absmask_rl` is
imported), and :mod:`~absmask_rl.interop.sb3` the mask in Stable-Baselines3's SAC (the ``sb3``
extra). ``run.py``'s task and distractor presets read without Hydra are
:func:`absmask_rl.envs.tasks.task_spec` and
:func:`absmask_rl.envs.distractors.family.distractor_family`."""
