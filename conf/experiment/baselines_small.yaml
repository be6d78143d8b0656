# @package _global_
# The baselines against the input mask, sized to one CPU machine: every method (-C, C+LN, -D,
# STG-C, group lasso, D+LN, DeepMDP, DBC) on cheetah-run and walker-walk, one SAC seed batch of three
# seeds per job, 20k frames per seed (5k of them random), the jobs in parallel on this machine.
#   python run.py -m +experiment=baselines_small hydra.launcher.n_jobs=<cores>
# A method is one option of the `method` group (conf/method/): a sweep over methods is a sweep
# over that group. Wall time: see the README, "Baselines".
defaults:
  - override /hydra/launcher: local

batch_seeds: 3
num_threads: 1
total_frames: 20000
algo:
  learning_starts: 5000
resume: true

hydra:
  sweep:
    dir: outputs/baselines_small
    subdir: ${hydra.job.num}_${task.name}_${hydra:runtime.choices.method}  # the method, not mask.mode
  sweeper:
    params:
      task: cheetah-run,walker-walk
      +method: critic,critic_ln,full,stg,group_lasso,layer_norm,deepmdp,dbc
