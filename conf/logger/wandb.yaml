# Weights & Biases through TorchRL's WandbLogger; offline by default (no account, no network).
backend: wandb
