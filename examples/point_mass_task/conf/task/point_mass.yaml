# point_mass.py's PointMass-v0 as a task preset: task=point_mass (hydra.searchpath=[file://conf]).
name: point_mass
backend: gym
id: point_mass:PointMass-v0   # Gymnasium's module:EnvId: the module is imported, and registers the id
velocity_scale: 1.0
max_episode_steps: null       # null: the registered TimeLimit (100 steps)
kwargs: {}
