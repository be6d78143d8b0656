# @package _global_
# The oracle (-O) of the paper's Figure-1 grid for TD3: the 12 tasks without distractors or mask,
# one job of 10 seeds each (12 jobs). Kept apart from grid_td3: its job directories would be named
# like -D's (mask=none).
#   python run.py -m +experiment=grid_td3_oracle hydra/launcher=slurm
defaults:
  - override /algo: td3
  - override /distractors: none
  - override /mask: none

batch_seeds: 10
resume: true

hydra:
  sweep:
    dir: outputs/grid_td3_oracle
  sweeper:
    params:
      task: walker-walk,walker-run,cheetah-run,hopper-hop,hopper-stand,finger-spin,finger-turn_easy,finger-turn_hard,fish-swim,fish-upright,reacher-hard,swimmer-swimmer6
