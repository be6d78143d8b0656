# @package _global_
# The LayerNorm "full" agent (D+LN): no mask, a LayerNorm after every hidden layer.
defaults:
  - override /mask: none
algo:
  layer_norm: true
