# Stochastic gates (Yamada et al., ICML 2020; runopti/stg) instead of the paper's sigmoid mask:
# z = clamp(mu + sigma * eps + 0.5, 0, 1), eps ~ N(0, 1) in updates, eps = 0 when acting and
# evaluating; lambda * sum_j Phi((mu_j + 0.5) / sigma) is added to the loss that trains the gates.
# Routed as the input mask: mask.routing=critic (null: critic) | actor | separate | shared; its
# runs are filed and labelled as stg (STG-<routing> in report.py), apart from the sigmoid masks'.
mode: stg
routing: null
gate: stg
sigma: 0.5         # the STG paper's
lam: 1.0e-4     # weight of the expected number of open gates (per seed, summed over inputs):
                   # the tuning grid's choice on cartpole-swingup and reacher-easy; 1e-2 closes
                   # every gate (docs/baselines.md)
init: 0.0          # initial mu (gates 0.5, as the paper's mask at phi = 0)
lr: null           # null: the lr of the optimizer that steps the gates
