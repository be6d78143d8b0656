# Entry config of study.py (the §6 controlled studies); the group `study` picks the study.
defaults:
  - study: linear_regression
  - _self_

seed: 0          # seed of the first experiment; seed k of a study is `seed + k`
num_threads: 1   # torch intra-op threads; 1 is fastest for these tiny tensors

hydra:
  run:
    dir: outputs/studies/${study.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/studies/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${study.name}/${hydra.job.num}_${hydra.job.override_dirname}
  job:
    name: study   # the log is study.log, whichever of absmask-study and python study.py started it
    chdir: false
    config:
      override_dirname:
        exclude_keys: [study]
