# DeepMind Control Suite swimmer-swimmer6 (§5.1).
name: swimmer-swimmer6
backend: dmc
domain: swimmer
task: swimmer6
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
