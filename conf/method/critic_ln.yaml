# @package _global_
# The input mask trained by the critic loss on the LayerNorm agent (C+LN): whether the mask adds
# to LayerNorm, the strongest "full" baseline (D+LN). Any routing composes the same way:
# mask=<mode> algo.layer_norm=true.
defaults:
  - override /mask: critic
algo:
  layer_norm: true
