# TD3, Appendix C.3 (Table 3) of the paper.
defaults:
  - /schema_td3@_here_   # its types and defaults: absmask_rl/run/config.py
  - _self_

learning_starts: 25_000    # uniform random actions before the first update
critic_lr: 3.0e-4          # also the mask's lr with mask=critic (released code)
