# Weights & Biases through TorchRL's WandbLogger; offline by default (no account, no network).
backend: wandb
mode: offline      # offline | online
project: absmask-rl
group: null
