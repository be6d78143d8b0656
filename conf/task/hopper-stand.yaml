# DeepMind Control Suite hopper-stand (§5.1).
name: hopper-stand
domain: hopper
task: stand
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
