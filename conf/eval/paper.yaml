# The paper's protocol (§5.1): 50 deterministic episodes after every training episode.
# About 50x as many evaluation steps as training steps.
source: eval_env              # eval_env | training_episodes
interval: episode
episodes: 50
max_steps: null               # null: the task's episode length (1000 on DMC)
resample_distractors: true
video: false                  # record each seed's first episode of every evaluation (mp4; logged)
video_every: 4                # render every 4th step (25 fps of cheetah's 100 Hz control)
video_height: 120             # small: rendering is software-only without a GPU (~0.05 s a frame)
video_width: 160
