# DeepMind Control Suite finger-spin (§5.1).
name: finger-spin
domain: finger
task: spin
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
