# DeepMind Control Suite fish-upright (§5.1).
name: fish-upright
domain: fish
task: upright
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
