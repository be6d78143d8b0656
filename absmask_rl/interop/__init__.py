"""The benchmark for code outside this stack: :mod:`~absmask_rl.interop.gymnasium_env` is the
Gymnasium environment ``absmask_rl/Distracted-v0`` (registered when :mod:`absmask_rl` is
imported), :mod:`~absmask_rl.interop.presets` reads ``run.py``'s task and distractor presets
without Hydra."""
