# @package _global_
# One trial of +experiment=tune_baselines: group lasso (GL) with mask.lam=1.0e-3.
defaults:
  - /method: group_lasso
mask:
  lam: 1.0e-3
