# @package _global_
# 5 controllable + 40 uncontrollable distractors: one count ratio of +experiment=breakdown_map.
distractors:
  n_controllable: 5
  n_uncontrollable: 40
