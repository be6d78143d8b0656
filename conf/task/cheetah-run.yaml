# DeepMind Control Suite cheetah-run (§5.1).
name: cheetah-run
backend: dmc
domain: cheetah
task: run
velocity_scale: 20   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
