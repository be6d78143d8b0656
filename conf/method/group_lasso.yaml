# @package _global_
# Group lasso on the first layers' input columns (GL), no gate.
defaults:
  - override /mask: group_lasso
