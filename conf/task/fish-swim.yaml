# DeepMind Control Suite fish-swim (§5.1).
name: fish-swim
backend: dmc
domain: fish
task: swim
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
