# DeepMind Control Suite fish-upright (§5.1).
name: fish-upright
backend: dmc
domain: fish
task: upright
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
