# @package _global_
# The oracle (-O) of the paper's Figure-1 grid for PPO: 12 tasks x 10 seeds without distractors
# or mask, one job of 10 seeds each (12 jobs, 120 runs).
#   python run.py -m +experiment=grid_ppo_oracle hydra/launcher=slurm
defaults:
  - override /algo: ppo
  - override /distractors: none
  - override /mask: none

batch_seeds: 10
resume: true

hydra:
  sweep:
    dir: outputs/grid_ppo_oracle
  sweeper:
    params:
      task: walker-walk,walker-run,cheetah-run,hopper-hop,hopper-stand,finger-spin,finger-turn_easy,finger-turn_hard,fish-swim,fish-upright,reacher-hard,swimmer-swimmer6
