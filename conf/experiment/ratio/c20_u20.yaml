# @package _global_
# 20 controllable + 20 uncontrollable distractors: one count ratio of +experiment=breakdown_map.
distractors:
  n_controllable: 20
  n_uncontrollable: 20
