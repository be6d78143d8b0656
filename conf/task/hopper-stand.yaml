# DeepMind Control Suite hopper-stand (§5.1).
name: hopper-stand
backend: dmc
domain: hopper
task: stand
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
