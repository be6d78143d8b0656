# The paper's protocol (§5.1): 50 deterministic episodes after every training episode.
# About 50x as many evaluation steps as training steps.
source: eval_env              # eval_env | training_episodes
interval: episode
episodes: 50
max_steps: 1000
resample_distractors: true
