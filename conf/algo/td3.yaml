# TD3, Appendix C.3 (Table 3) of the paper.
defaults:
  - /schema/algo/td3@_here_   # its types and defaults: absmask_rl/run/config.py
  - _self_

name: td3
family: off_policy
total_frames: 1_000_000
hidden_sizes: [256, 256]
activation: relu
layer_norm: false         # true: LayerNorm after every hidden layer of actor and critics (the stronger -D baseline)
num_q_nets: 2
gamma: 0.99
tau: 0.005                 # soft target update, every policy_delay-th critic update
batch_size: 256
buffer_size: 1_000_000     # capped at total_frames
learning_starts: 25_000    # uniform random actions before the first update
utd_ratio: 1
frames_per_batch: 1
actor_lr: 3.0e-4
critic_lr: 3.0e-4          # also the mask's lr with mask=critic (released code)
max_grad_norm: null        # no gradient clipping
policy_delay: 2            # actor and target networks update every 2nd critic update
target_noise: 0.2          # std of the target policy smoothing noise
target_noise_clip: 0.5
exploration_noise: 0.1     # std of the Gaussian noise added to the actor's output, clipped to the bounds
