# DeepMind Control Suite walker-run (§5.1).
name: walker-run
backend: dmc
domain: walker
task: run
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
