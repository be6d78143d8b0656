# Ornstein-Uhlenbeck noise: x_{t+1} = x_t + theta (mu - x_t) + sigma * eps, theta ~ U(theta_low,
# theta_high) per dimension (lag-1 autocorrelation 1 - theta), x_0 from the stationary law.
defaults:
  - paper
  - _self_
family: ou
uncontrollable: ou
theta_low: 0.01
theta_high: 0.2
sigma: 0.1
