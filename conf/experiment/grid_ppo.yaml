# @package _global_
# The paper's Figure-1 grid for PPO with distractors: 12 tasks x 5 variants (-D, -A, -C, -AC and
# the shared mask, PPO's default), one job of 10 seeds each (60 jobs, 600 runs of 3M frames).
# The oracle is grid_ppo_oracle.
#   python run.py -m +experiment=grid_ppo hydra/launcher=slurm
defaults:
  - override /algo: ppo

batch_seeds: 10
resume: true

hydra:
  sweep:
    dir: outputs/grid_ppo
  sweeper:
    params:
      task: walker-walk,walker-run,cheetah-run,hopper-hop,hopper-stand,finger-spin,finger-turn_easy,finger-turn_hard,fish-swim,fish-upright,reacher-hard,swimmer-swimmer6
      mask: none,actor,critic,separate,shared
