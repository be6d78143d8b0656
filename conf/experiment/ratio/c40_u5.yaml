# @package _global_
# 40 controllable + 5 uncontrollable distractors: one count ratio of +experiment=breakdown_map.
distractors:
  n_controllable: 40
  n_uncontrollable: 5
