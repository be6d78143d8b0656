# DeepMind Control Suite walker-walk (§5.1).
name: walker-walk
domain: walker
task: walk
velocity_scale: 60   # observation keys containing "velocity" are divided by this (released code)
