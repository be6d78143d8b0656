# DBC (Zhang et al. 2021) for states, SAC only, mask=none: DeepMDP's encoder and latent models
# plus the bisimulation loss (|z_i - z_j|_1 - (|r_i - r_j| + gamma W_2(p_i, p_j)))^2 on pairs of
# the batch, weighted by bisim_coef. Defaults: the state-based DMC config of
# understanding-metric-learning (dmc_state.yaml) and DBC's agents.
name: dbc
latent_dim: 50               # encoder_feature_dim
hidden_sizes: [256, 256]     # the state-based `mlp` encoder (LeakyReLU)
model_hidden: 512            # transition and reward models: one hidden layer, LayerNorm, ReLU
encoder_lr: 1.0e-3           # the encoder's Adam (critic and auxiliary gradients)
model_lr: 1.0e-3             # decoder_lr: the transition and reward models
model_weight_decay: 1.0e-7   # decoder_weight_lambda
encoder_tau: 0.05            # Polyak rate of the target critic's encoder
bisim_coef: 5.0              # weight of the bisimulation loss: the tuning grid's choice on
                             # cartpole-swingup and reacher-easy (DBC's own: 0.5; docs/baselines.md)
