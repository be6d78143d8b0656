# DeepMDP (Gelada et al. 2019) for states, SAC only, mask=none: a shared MLP encoder z = phi(s)
# (trained by the critic and the auxiliary losses; the actor sees it detached), a latent
# transition model p(z'|z, a) (Gaussian, NLL) and a reward model r(z, a) (MSE). Defaults: the
# state-based DMC config of understanding-metric-learning (dmc_state.yaml) and DBC's agents.
name: deepmdp
latent_dim: 50               # encoder_feature_dim
hidden_sizes: [256, 256]     # the state-based `mlp` encoder (LeakyReLU)
model_hidden: 512            # transition and reward models: one hidden layer, LayerNorm, ReLU
encoder_lr: 1.0e-3           # the encoder's Adam (critic and auxiliary gradients)
model_lr: 1.0e-3             # decoder_lr: the transition and reward models
model_weight_decay: 1.0e-7   # decoder_weight_lambda
encoder_tau: 0.05            # Polyak rate of the target critic's encoder
