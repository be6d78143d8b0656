# @package _global_
# The paper's input mask trained by the critic loss (-C): the method the baselines are compared with.
defaults:
  - override /mask: critic
