# DeepMind Control Suite finger-spin (§5.1).
name: finger-spin
backend: dmc
domain: finger
task: spin
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
