# DeepMind Control Suite hopper-hop (§5.1).
name: hopper-hop
domain: hopper
task: hop
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
