# LIMIT (negative control): the paper's distractors, then the networks see y = A [s; n], a random
# orthogonal mixing of task state and distractors (one A per seed, shared by training and evaluation).
# No per-input mask can separate them; the inputs are labelled mixed[i] and the gate AUROC is undefined.
defaults:
  - paper
  - _self_
family: projection
projection: true
