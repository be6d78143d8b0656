# @package _global_
# One trial of +experiment=tune_baselines: DBC with aux.bisim_coef=5.0.
defaults:
  - /method: dbc
aux:
  bisim_coef: 5.0
