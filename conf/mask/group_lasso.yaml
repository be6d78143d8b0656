# Group lasso on the first layer's input columns (no gate): lambda * sum_j ||W[:, j]||_2 is added
# to the actor loss for the actor's first layer and to the critic loss for each Q net's, j over the
# observation's inputs, which the networks read standardised, (x_j - m_j) / sd_j, with m and sd
# measured per seed on the first update's batch and then fixed (the group-lasso convention);
# plain subgradient through Adam (why: modules/group_lasso.py).
# Relevance score of an input, for figures and AUROC: its column norm over the largest.
mode: group_lasso
lam: 1.0e-3     # weight of the column norms' sum (per network and seed), >= 0: the tuning
                   # grid's choice on cartpole-swingup and reacher-easy (docs/baselines.md)
scale: standardised  # standardised: the nets read standardised inputs (invariant from the start)
                     # | std: raw inputs, each column weighted by its input's batch sd | none
