# Study B (§6.2, Fig. 4, 11, 12): DQN policy evaluation in a toy MDP with distractors.
name: toy_mdp
variants: [oracle, full, mask]
temperature: 1.0           # mask temperature T (the paper sweeps 1, 10, 50)
mdp_seed: 0                # RandMDP seed; the paper's figures use 0
n_states: 20               # evaluation grid linspace(0, 1, n_states)
gamma: 0.9                 # discount of the ground truth and (by default) of the DQN
vi_tolerance: 1.0e-5       # value iteration stops when the sup-norm change is below this
n_seeds: 20
episodes: 2000
episode_length: 10
n_controllable: 10
n_uncontrollable: 10
hidden: [10, 10]
lr: 1.0e-3
batch_size: 64
buffer_size: 10000
eps_start: 1.0
eps_decay: 0.995           # epsilon is multiplied by this after every episode
eps_end: 0.01
target_update_episodes: 100
significance: 0.05         # p-value threshold of the paired t-tests
reference_protocol: false  # true: the released code's DQN gamma, terminal time limit, fresh eval constants
reference_gamma: 0.99      # DQN discount under reference_protocol
