# Controllable with memory: x_{t+1} = rho x_t + W a_t + b, an object the agent pushes that does not
# matter for reward; b ~ U(0.1, 0.2) puts the action-free fixed point b / (1 - rho) in the paper's
# [1, 2]. Uncontrollable block: the paper's.
defaults:
  - paper
  - _self_
family: integrated
controllable: integrated
rho: 0.9
bias_low: 0.1
bias_high: 0.2
