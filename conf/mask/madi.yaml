# MaDi (-M, Grooten et al. 2023) for states: s_tilde = M(s) * s with a masker M(s) = sigmoid(MLP(s)),
# trained by the critic loss only; the actor sees M(s).detach() * s. SAC and TD3 only.
mode: madi
hidden_sizes: [64, 64]   # two hidden layers, as MaDi's three-layer masker; ~1/10 of a critic's compute
activation: relu
lr: null                 # null: the critic's lr (MaDi's masker uses the critic's)
