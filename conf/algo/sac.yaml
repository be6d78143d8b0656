# Soft Actor-Critic, Appendix C.1 (Table 1) of the paper.
defaults:
  - /schema/algo/sac@_here_   # its types and defaults: absmask_rl/run/config.py
  - _self_

name: sac
family: off_policy
total_frames: 1_000_000
hidden_sizes: [256, 256]
activation: relu
layer_norm: false         # true: LayerNorm after every hidden layer of actor and critics (the stronger -D baseline)
num_q_nets: 2
gamma: 0.99
tau: 0.005                # soft target update
batch_size: 256
buffer_size: 5_000_000    # capped at total_frames
learning_starts: 10_000   # uniform random actions before the first update
utd_ratio: 1              # gradient updates per collected frame
frames_per_batch: 1       # frames collected between update rounds (1: the paper's step-by-step loop)
actor_lr: 3.0e-4
critic_lr: 1.0e-3
alpha_lr: 1.0e-3          # not in Table 1; CleanRL's SAC uses the critic lr
alpha_init: 1.0
target_entropy: auto      # -|A|
max_grad_norm: 10.0       # per optimizer (actor, critic); null disables
