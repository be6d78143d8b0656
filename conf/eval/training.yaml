# Returns of the training episodes as they complete, one row per interval (the paper's protocol
# for PPO, §5.1). No separate evaluation env.
source: training_episodes
