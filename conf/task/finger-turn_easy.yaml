# DeepMind Control Suite finger-turn_easy (§5.1).
name: finger-turn_easy
backend: dmc
domain: finger
task: turn_easy
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
