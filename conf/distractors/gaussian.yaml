# I.i.d. Gaussian noise dimensions: x ~ N(mu, sigma^2), mu ~ U(mean_low, mean_high); sigma = 1/sqrt(3),
# the standard deviation of the paper's U(mu - 1, mu + 1). The common "noise dimensions" setup; the
# matched control of noisy_tv. Controllable block: the paper's.
defaults:
  - paper
  - _self_
family: gaussian
uncontrollable: gaussian
sigma: 0.57735
