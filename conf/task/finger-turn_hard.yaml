# DeepMind Control Suite finger-turn_hard (§5.1).
name: finger-turn_hard
backend: dmc
domain: finger
task: turn_hard
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
