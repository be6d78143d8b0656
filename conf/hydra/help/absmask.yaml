# absmask-run --help: our own header, the config groups, the docs; the full config stays behind --cfg job.
app_name: absmask-run
header: |
  absmask-rl: train SAC, TD3 or PPO with a learnable input mask against task-irrelevant inputs.
  A run is one line of group choices (group=option) and key overrides (key=value):

    absmask-run +experiment=quickstart                        # the first run (docs: Quickstart)
    absmask-run algo=td3 task=fish-swim mask=critic           # one run (the paper's 1M frames)
    absmask-run task=walker-walk batch_seeds=10               # seeds 0..9 in one process
    absmask-run -m mask=none,critic seed=0,1,2                # a sweep (Hydra multirun)
    absmask-run task=walker-walk resume=outputs/sac/walker-walk/critic/<run>   # continue it: its overrides + resume=<dir>

  (python run.py in a checkout is the same command.)

  Groups: task (any dm_control or Gymnasium MuJoCo task), distractors (the family), mask (the
  method), aux (auxiliary-loss baselines), algo, eval, logger, experiment (presets), method
  (baseline names for sweeps), tune (the baselines' tuning trials). Your own method, distractor
  kind or task: docs "Extending".
footer: |
  Every key, its default and meaning: absmask-run --cfg job, and the docs' Configuration page
  (docs/configuration.md; the site: mkdocs serve). Hydra's own flags: absmask-run --hydra-help
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==

  $APP_CONFIG_GROUPS

  ${hydra.help.footer}
