# @package _global_
# Stochastic gates with an L0 penalty (Yamada et al. 2020), routed as -C (STG-C).
defaults:
  - override /mask: stg
