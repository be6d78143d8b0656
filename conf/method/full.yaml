# @package _global_
# No mask (-D, "full"): every input reaches both networks.
defaults:
  - override /mask: none
