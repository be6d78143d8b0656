# DeepMind Control Suite swimmer-swimmer6 (§5.1).
name: swimmer-swimmer6
domain: swimmer
task: swimmer6
velocity_scale: 1   # observation keys containing "velocity" are divided by this (released code)
