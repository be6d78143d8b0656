# The paper's protocol (§5.1): 50 deterministic episodes after every training episode.
# About 50x as many evaluation steps as training steps.
interval: episode
episodes: 50
