# LIMIT: uncontrollable distractors that add to the reward, r' = r + c * mean_k (x_k - mu_k), with
# slow Ornstein-Uhlenbeck inputs so the term is predictable: relevant for value prediction,
# irrelevant for control. episode_reward (the evaluation return) stays the task's own.
defaults:
  - paper
  - _self_
family: reward_coupled
uncontrollable: ou
theta_low: 0.01
theta_high: 0.05
sigma: 0.1
reward_coupling: 1.0
