# Group lasso on the first layer's input columns (no gate): lambda * sum_j sd_j ||W[:, j]||_2 is
# added to the actor loss for the actor's first layer and to the critic loss for each Q net's, j
# over the observation's inputs, sd_j input j's standard deviation in the update's batch (the group
# lasso on standardised inputs); plain subgradient through Adam (why: modules/group_lasso.py).
# Relevance score of an input, for figures and AUROC: its weighted column norm over the largest.
mode: group_lasso
lam: 1.0e-4     # weight of the column norms' sum (per network and seed), >= 0; 1e-2 made
                   # the actor blind on cheetah-run (docs/baselines.md)
scale: std      # std: weight each column by its input's deviation (scale-free) | none: unweighted
