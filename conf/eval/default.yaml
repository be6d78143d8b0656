# Deterministic evaluation every 10k frames, 10 episodes, on the evaluation env.
source: eval_env              # eval_env | training_episodes
interval: 10_000              # frames between evaluations, or "episode" (after every training episode)
episodes: 10
max_steps: 1000               # steps per evaluation episode (DMC episodes are 1000 steps)
resample_distractors: true    # fresh evaluation distractor parameters at every evaluation (released code)
