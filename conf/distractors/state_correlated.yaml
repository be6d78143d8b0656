# LIMIT: redundant distractors, noisy linear functions of the task's own inputs,
# x = C s + sigma * eps, C ~ N(0, weight_scale^2 / R): not needed, but informative, so "irrelevant"
# is not well defined (labelled redundant:state_correlated[k]). Controllable block: the paper's.
defaults:
  - paper
  - _self_
family: state_correlated
uncontrollable: state_correlated
weight_scale: 1.0
sigma: 0.1
