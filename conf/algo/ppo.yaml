# PPO, Appendix C.2 (Table 2) of the paper.
defaults:
  - /schema_ppo@_here_   # its types and defaults: absmask_rl/run/config.py
  # Absolute packages: this file's own package is `algo`. A mask=/eval= override still wins.
  - override /mask@_global_.mask: shared        # the paper's PPO default (§5.2)
  - override /eval@_global_.eval: training      # returns of training episodes (§5.1)
  - _self_

total_frames: 3_000_000
hidden_sizes: [64, 64]         # separate actor and critic MLPs
activation: tanh
max_grad_norm: 0.5
