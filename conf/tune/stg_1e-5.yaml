# @package _global_
# One trial of +experiment=tune_baselines: STG-C with mask.lam=1.0e-5.
defaults:
  - /method: stg
mask:
  lam: 1.0e-5
