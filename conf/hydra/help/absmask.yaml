# run.py --help: our own header, the config groups, the docs; the full config stays behind --cfg job.
app_name: run.py
header: |
  absmask-rl: train SAC, TD3 or PPO with a learnable input mask against task-irrelevant inputs.
  A run is one line of group choices (group=option) and key overrides (key=value):

    python run.py +experiment=quickstart                      # the first run: ~5 minutes on 2 cores
    python run.py algo=td3 task=fish-swim mask=critic         # one run (the paper's 1M frames)
    python run.py task=walker-walk batch_seeds=10             # seeds 0..9 in one process
    python run.py -m mask=none,critic seed=0,1,2              # a sweep (Hydra multirun)
    python run.py resume=outputs/sac/walker-walk/critic/<run> # continue an interrupted job

  Groups: task (any dm_control or Gymnasium MuJoCo task), distractors (the family), mask (the
  method), aux (auxiliary-loss baselines), algo, eval, logger, experiment (presets), method
  (baseline names for sweeps), tune (the baselines' tuning trials). Your own method, distractor
  kind or task: docs "Extending".
footer: |
  Every key, its default and meaning: python run.py --cfg job, and the docs' Configuration page
  (docs/configuration.md; the site: mkdocs serve). Hydra's own flags: python run.py --hydra-help
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==

  $APP_CONFIG_GROUPS

  ${hydra.help.footer}
