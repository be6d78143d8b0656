# @package _global_
# The first run: SAC with the critic-trained mask learns cartpole-balance among 20 + 20 distractors
# in a few minutes on one CPU core (timed in docs "Quickstart"):   absmask-run +experiment=quickstart
# Its last lines name the run directory and the command that plots it (absmask-report <dir>).
defaults:
  - override /task: cartpole-balance
  - override /mask: critic
  - override /logger: csv

total_frames: 20000
num_threads: 1               # nets this small gain nothing from a second thread, and lose much when a core is busy
algo:
  hidden_sizes: [128, 128]   # the paper's 256 x 256 learns too, 2-3x slower on a laptop CPU
  critic_lr: 3.0e-4          # Haarnoja et al.'s SAC value (the paper's 1e-3 left some seeds near random at 20k frames)
  alpha_init: 0.1            # as pytorch_sac on DMC: less random acting while only 5 of 45 inputs matter
  learning_starts: 1000      # uniform random actions first
eval:
  interval: 2000             # frames between evaluations (each: 5 episodes of 1000 steps)
  episodes: 5

hydra:
  run:
    dir: outputs/quickstart/${now:%Y-%m-%d_%H-%M-%S}
