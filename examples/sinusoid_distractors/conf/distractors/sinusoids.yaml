# Sinusoids with a random frequency and phase per input (sinusoids.py) instead of the paper's
# uniform noise; the controllable block stays the paper's. distractors=sinusoids.
defaults:
  - paper          # the package's preset: counts and the controllable block's options
  - _self_
family: sinusoids
uncontrollable: sinusoids.Sinusoid   # a Kind subclass by import path (installed or on PYTHONPATH)
freq_low: 0.01
freq_high: 0.1
mean_low: 1.0
mean_high: 2.0
amplitude: 1.0
