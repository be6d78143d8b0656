# Soft Actor-Critic, Appendix C.1 (Table 1) of the paper.
defaults:
  - /schema_sac@_here_   # its types and defaults: absmask_rl/run/config.py
  - _self_

buffer_size: 5_000_000    # capped at total_frames
max_grad_norm: 10.0       # per optimizer (actor, critic); null disables
