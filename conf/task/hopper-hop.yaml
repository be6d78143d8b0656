# DeepMind Control Suite hopper-hop (§5.1).
name: hopper-hop
backend: dmc
domain: hopper
task: hop
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
time_limit: null     # seconds per episode; null: the task's own (1000 control steps)
