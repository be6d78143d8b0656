# DeepMind Control Suite reacher-hard (§5.1).
name: reacher-hard
backend: dmc
domain: reacher
task: hard
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
