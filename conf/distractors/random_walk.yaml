# A bounded random walk: x_{t+1} = clip(x_t + sigma * eps, mu - delta, mu + delta), eps ~ N(0, 1),
# x_0 ~ U(mu - delta, mu + delta) (its stationary law). Temporally correlated, uncontrollable, the
# paper's range. Lag-1 autocorrelation about 1 - 3 sigma^2 / (2 delta^2) = 0.985.
defaults:
  - paper
  - _self_
family: random_walk
uncontrollable: random_walk
sigma: 0.1
