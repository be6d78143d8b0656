# PPO, Appendix C.2 (Table 2) of the paper.
defaults:
  - /schema/algo/ppo@_here_   # its types and defaults: absmask_rl/run/config.py
  # Absolute packages: this file's own package is `algo`. A mask=/eval= override still wins.
  - override /mask@_global_.mask: shared        # the paper's PPO default (§5.2)
  - override /eval@_global_.eval: training      # returns of training episodes (§5.1)
  - _self_

name: ppo
family: on_policy
total_frames: 3_000_000
hidden_sizes: [64, 64]         # separate actor and critic MLPs
activation: tanh
layer_norm: false              # SAC and TD3 only
gamma: 0.99
gae_lambda: 0.95
frames_per_batch: 2000         # rollout length
num_minibatches: 40            # minibatches of frames_per_batch / num_minibatches, without replacement
epochs: 10
lr: 3.0e-4                     # one Adam for actor, critic and masks
anneal_lr: true                # linearly to 0 over the whole budget
max_grad_norm: 0.5
clip_epsilon: 0.2
clip_value: true               # clipped value loss (same epsilon)
entropy_coeff: 0.0
critic_coeff: 0.5              # times TorchRL's l2 value loss (v - v_target)^2
normalize_advantage: true      # per minibatch
init_log_std: 0.0              # state-independent log-std at start
normalize_observations: true   # running mean/std of the relevant observation, before the distractors
obs_clip: 10.0
normalize_rewards: true        # reward / running std of the discounted return
reward_clip: 10.0
