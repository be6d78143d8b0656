# @package _global_
# The tuning protocol of the baselines' one hyperparameter each (docs/baselines.md, "Tuning
# protocol"): a log-spaced grid of STG's and group lasso's mask.lam and DBC's aux.bisim_coef, on
# two tasks that no reported comparison uses, SAC with the default distractors, one batch of five
# seeds (100-104, apart from the reported seeds) per job, 100k frames per seed (10k random).
#   python run.py -m +experiment=tune_baselines hydra.launcher.n_jobs=<cores>
#   python report.py outputs/tune_baselines --tuning
# 12 trials x 2 tasks = 24 jobs. Expected cost (from distractor_scaling's 5-seed batches): about
# 3 h per STG or group-lasso job on one core and 4.5 h per DBC job, about 85 core-hours in all.
# A trial is one preset of the `tune` group (conf/tune/<method>_<value>.yaml: the method and its
# value), so the sweep is trials x tasks with Hydra's basic sweeper, each job named by its trial.
defaults:
  - override /hydra/launcher: local
  - override /algo: sac
  - override /distractors: paper

seed: 100
batch_seeds: 5
num_threads: 1
total_frames: 100000
algo:
  learning_starts: 10000
resume: true

hydra:
  sweep:
    dir: outputs/tune_baselines
    subdir: ${hydra.job.num}_${task.name}_${hydra:runtime.choices.tune}
  sweeper:
    params:
      task: cartpole-swingup,reacher-easy
      +tune: >-
        stg_1e-5,stg_1e-4,stg_1e-3,stg_1e-2,group_lasso_1e-5,group_lasso_1e-4,group_lasso_1e-3,group_lasso_1e-2,dbc_5e-3,dbc_5e-2,dbc_5e-1,dbc_5e0
