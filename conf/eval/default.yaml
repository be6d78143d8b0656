# Deterministic evaluation every 10k frames, 10 episodes, on the evaluation env.
source: eval_env              # eval_env | training_episodes
interval: 10_000              # frames between evaluations, or "episode" (after every training episode)
episodes: 10
max_steps: null               # steps per evaluation episode; null: the task's episode length (1000 on DMC)
resample_distractors: true    # fresh evaluation distractor parameters at every evaluation (released code)
video: false                  # record each seed's first episode of every evaluation (mp4; logged)
video_every: 4                # render every 4th step (25 fps of cheetah's 100 Hz control)
video_height: 120             # small: rendering is software-only without a GPU (~0.05 s a frame)
video_width: 160
