# DeepMind Control Suite cheetah-run (§5.1).
name: cheetah-run
domain: cheetah
task: run
velocity_scale: 20   # observation keys containing "velocity" are divided by this (released code)
