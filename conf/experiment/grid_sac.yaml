# @package _global_
# The paper's Figure-1 grid for SAC with distractors: 12 tasks x 5 variants (-D, -A, -C, -AC, -M),
# one job of 10 seeds each (60 jobs, 600 runs of 1M frames). The oracle is grid_sac_oracle.
#   python run.py -m +experiment=grid_sac hydra/launcher=slurm      # or hydra/launcher=local
# resume=true with a fixed sweep directory: re-running the command continues or skips every job.
defaults:
  - override /algo: sac

batch_seeds: 10
resume: true

hydra:
  sweep:
    dir: outputs/grid_sac
  sweeper:
    params:
      task: walker-walk,walker-run,cheetah-run,hopper-hop,hopper-stand,finger-spin,finger-turn_easy,finger-turn_hard,fish-swim,fish-upright,reacher-hard,swimmer-swimmer6
      mask: none,actor,critic,separate,madi
