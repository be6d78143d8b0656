# No distractors: the oracle input (the task's own observation only).
defaults:
  - paper
  - _self_
n_controllable: 0
n_uncontrollable: 0
