# The paper's family (§5.1): 20 controllable (x = W a + b) + 20 uncontrollable
# (x ~ U(mu - delta, mu + delta)) distractors, with the released code's ranges. Parameters are
# drawn once per experiment from the seed. Every other family starts from these keys.
family: paper
n_controllable: 20
n_uncontrollable: 20
controllable: linear       # the controllable block's kind: linear | integrated
uncontrollable: uniform    # the uncontrollable block's kind: uniform | gaussian | random_walk | ou | switching | noisy_tv | marginal | state_correlated
projection: false          # true: the networks see A [s; n], a random orthogonal mixing (a negative control)
reward_coupling: 0.0       # c: r' = r + c * mean_k (x_k - mu_k) over the uncontrollable inputs (0: off)
weight_low: 0.0
weight_high: null     # null: 1 / |A|
bias_low: 1.0
bias_high: 2.0
mean_low: 1.0
mean_high: 2.0
delta: 1.0
