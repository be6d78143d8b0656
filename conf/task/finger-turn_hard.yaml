# DeepMind Control Suite finger-turn_hard (§5.1).
name: finger-turn_hard
domain: finger
task: turn_hard
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
