# absmask-rl: one training run. Every key is documented in the docs ("Configuration").
defaults:
  - schema          # the types and defaults of every key: absmask_rl/run/config.py (RunConfig)
  - task: cheetah-run
  - distractors: paper
  - mask: critic
  - aux: none         # deepmdp | dbc: the auxiliary-loss baselines (SAC, mask=none)
  - logger: wandb
  - eval: default
  - algo: sac        # last: an algo may override the mask/eval defaults (ppo does)
  - override hydra/help: absmask   # run.py --help: conf/hydra/help/absmask.yaml
  - _self_

# Every root key's default is the schema's (seed 0, one seed per process, cpu, fp32, no compile,
# the algorithm's total_frames, a training log every 1000 frames); set one here to change it.

hydra:
  run:
    dir: outputs/${algo.name}/${task.name}/${mask.mode}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${algo.name}_${task.name}_${mask.mode}_seed${seed}
  callbacks:
    sweep_summary:  # -m: the sweep ends with "done: N jobs in <dir> (...)" and its report command
      _target_: absmask_rl.run.cli.SweepSummary
  job:
    name: run     # the log is run.log, whichever of absmask-run and python run.py started it
    chdir: false
