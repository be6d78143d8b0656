# Group lasso on the first layer's input columns (no gate): lambda * sum_j ||W[:, j]||_2 is added
# to the actor loss for the actor's first layer and to the critic loss for each Q net's, j over the
# observation's inputs; plain subgradient through Adam (why: modules/group_lasso.py). Relevance
# score of an input, for figures and AUROC: its column norm over the largest, per network.
mode: group_lasso
lam: 1.0e-4     # weight of the column norms' sum (per network and seed), >= 0; 1e-2 made
                   # the actor blind on cheetah-run (docs/baselines.md)
