# VaGraM's distractor dimensions (pairlab/vagram, mbrl/env/distractor_dimensions.py, switching):
# y = A d_t, d_{t+1} = y + 0.1 sin(B y), each dimension reset to a fixed random vector when |d| > 20;
# A ~ N(0, 1), B ~ N(0, 10)^2, d_0 ~ N(0, 0.1^2). Chaotic, uncontrollable; input = gain * d.
defaults:
  - paper
  - _self_
family: switching
uncontrollable: switching
gain: 1.0
