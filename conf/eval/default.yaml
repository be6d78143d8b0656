# Deterministic evaluation every 10k frames, 10 episodes, on the evaluation env.
