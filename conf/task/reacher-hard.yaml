# DeepMind Control Suite reacher-hard (§5.1).
name: reacher-hard
domain: reacher
task: hard
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
