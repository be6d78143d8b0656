# @package _global_
# Every distractor family, -D vs -C, on cheetah-run and walker-walk: 11 families x 2 masks x 2 tasks
# = 44 SAC jobs of a 3-seed batch, 20k frames per seed (5k random), sized for one CPU machine.
#   python run.py -m +experiment=distractor_families hydra.launcher.n_jobs=<cores>
# Expected wall time (README, "Distractor families"; AVX2 EPYC, one job per core): about 14
# core-hours (2 cores: about 7 h; 16 cores: about 1 h); a noisy_tv job about 25 min, others 19.
defaults:
  - override /hydra/launcher: local

batch_seeds: 3
num_threads: 1
total_frames: 20000
algo:
  learning_starts: 5000
eval:
  interval: 5000
logger:
  backend: csv
resume: true

hydra:
  sweep:
    dir: outputs/distractor_families
  sweeper:
    params:
      task: cheetah-run,walker-walk
      mask: none,critic
      distractors: paper,gaussian,random_walk,ou,switching,noisy_tv,marginal,integrated,projection,state_correlated,reward_coupled
