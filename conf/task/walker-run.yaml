# DeepMind Control Suite walker-run (§5.1).
name: walker-run
domain: walker
task: run
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
