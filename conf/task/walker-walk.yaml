# DeepMind Control Suite walker-walk (§5.1).
name: walker-walk
backend: dmc
domain: walker
task: walk
velocity_scale: 60   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
