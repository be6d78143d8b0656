# DeepMind Control Suite fish-swim (§5.1).
name: fish-swim
domain: fish
task: swim
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
