# @package _global_
# The first run: SAC with the critic-trained mask learns cartpole-balance among 20 + 20 distractors
# in about 4-5 minutes on 2 CPU cores (docs "Quickstart"):   python run.py +experiment=quickstart
# Its last lines name the run directory and the command that plots it (python report.py <dir>).
defaults:
  - override /task: cartpole-balance
  - override /mask: critic
  - override /logger: csv

total_frames: 20000
algo:
  hidden_sizes: [128, 128]   # the paper's 256 x 256 learns too, 2-3x slower on a laptop CPU
  batch_size: 128
  learning_starts: 1000      # uniform random actions first
eval:
  interval: 2000             # frames between evaluations (each: 5 episodes of 1000 steps)
  episodes: 5

hydra:
  run:
    dir: outputs/quickstart/${now:%Y-%m-%d_%H-%M-%S}
