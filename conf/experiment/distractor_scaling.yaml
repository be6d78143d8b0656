# @package _global_
# Where the mask breaks: the distractor-to-relevant ratio swept over 1:1, 3:1, 10:1 and 30:1 for -D
# and -C (SAC, the paper's family, half controllable and half uncontrollable). walker-walk and
# fish-swim both have 24 relevant inputs, so 12 + 12, 36 + 36, 120 + 120 and 360 + 360 distractors
# are those ratios exactly. 4 ratios x 2 masks x 2 tasks = 16 jobs of a 5-seed batch, 300k frames.
#   python run.py -m +experiment=distractor_scaling hydra/launcher=slurm_per_core
# Expected cost (README, "Distractor families"; AVX2 EPYC): about 200 core-hours, 9 h (12 + 12)
# to 18 h (360 + 360) per job on one core; a cluster job each.
batch_seeds: 5
total_frames: 300000
logger:
  backend: csv
resume: true

hydra:
  sweep:
    dir: outputs/distractor_scaling
  sweeper:
    params:
      task: walker-walk,fish-swim
      mask: none,critic
      distractors.n_controllable: 12,36,120,360

distractors:
  n_uncontrollable: ${distractors.n_controllable}
