# 20 controllable (x = W a + b) + 20 uncontrollable (x ~ U(mu - delta, mu + delta)) distractors, §5.1,
# with the released code's ranges. Parameters are drawn once per experiment from the seed.
n_controllable: 20
n_uncontrollable: 20
weight_low: 0.0
weight_high: null     # null: 1 / |A|
bias_low: 1.0
bias_high: 2.0
mean_low: 1.0
mean_high: 2.0
delta: 1.0
