# @package _global_
# A small SAC comparison sized to one CPU machine: -D vs -C on cheetah-run and walker-walk, four
# seeds per job, 50k frames per seed (5k of them random), the jobs in parallel on this machine.
#   python run.py -m +experiment=small_cpu hydra.launcher.n_jobs=<cores>
# Expected wall time (docs, "The paper's grid"): about 2 h on 2 cores, 1 h on 4.
defaults:
  - override /hydra/launcher: local

batch_seeds: 4
num_threads: 1
total_frames: 50000
algo:
  learning_starts: 5000
resume: true

hydra:
  sweep:
    dir: outputs/small_cpu
  sweeper:
    params:
      task: cheetah-run,walker-walk
      mask: none,critic
