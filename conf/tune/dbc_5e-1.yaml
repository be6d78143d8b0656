# @package _global_
# One trial of +experiment=tune_baselines: DBC with aux.bisim_coef=0.5.
defaults:
  - /method: dbc
aux:
  bisim_coef: 0.5
