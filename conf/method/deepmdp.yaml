# @package _global_
# DeepMDP for states (SAC): a shared encoder with latent transition and reward losses.
defaults:
  - override /mask: none
  - override /aux: deepmdp
