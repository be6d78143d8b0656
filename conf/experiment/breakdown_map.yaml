# @package _global_
# Where the mask breaks: tasks x distractor families x count ratios x {-D (mask=none), -C
# (mask=critic)}, SAC, one 3-seed batch per job. 2 tasks x 5 families x 3 ratios x 2 masks = 60 jobs
# of 5k frames per seed (1k random), sized to run on a 2-core machine in under 2 hours.
#   python run.py -m +experiment=breakdown_map hydra.launcher.n_jobs=<cores>
#   python report.py outputs/breakdown_map --map
# Families: i.i.d. uniform (paper), bounded random walk, Ornstein-Uhlenbeck, a noisy TV (a second
# physics env's state) and integrated (a controllable object with memory, pushed by the actions).
# Ratios, as controllable + uncontrollable counts against the task's relevant inputs (cheetah-run
# 17, walker-walk 24): the paper's 20 + 20, 5 + 40 (more uncontrollable than relevant) and 40 + 5
# (more controllable than relevant). Cost (docs "Where the mask breaks", AMD EPYC): about 2.6
# core-hours, 1 h 20 min on 2 cores (2.2 min a cheetah-run job, 3.0 a walker-walk one).
# A cluster budget is the same map with larger numbers, e.g.
#   python run.py -m +experiment=breakdown_map total_frames=300000 algo.learning_starts=5000 \
#     eval.interval=10000 eval.episodes=10 batch_seeds=5 hydra/launcher=slurm_per_core
# and a further method axis is one more sweep value: mask=none,critic,stg (or a plugin's mode).
defaults:
  - override /hydra/launcher: local

batch_seeds: 3
num_threads: 1
total_frames: 5000
algo:
  learning_starts: 1000
eval:
  interval: 2500
  episodes: 4
logger:
  backend: csv
resume: true

hydra:
  sweep:
    dir: outputs/breakdown_map
    subdir: ${hydra.job.num}_${task.name}_${distractors.family}_c${distractors.n_controllable}_u${distractors.n_uncontrollable}_${mask.mode}
  sweeper:
    params:
      task: cheetah-run,walker-walk
      distractors: paper,random_walk,ou,noisy_tv,integrated
      +experiment/ratio: c20_u20,c5_u40,c40_u5
      mask: none,critic
