# A "noisy TV": n_uncontrollable dimensions (drawn per experiment) of the full state of a second
# dm_control env driven by uniform random actions (Voelcker et al., RLC 2024): physically structured,
# temporally correlated, uncontrollable. Pays a second physics step per env step. Matched control:
# distractors=gaussian with the same n_uncontrollable.
defaults:
  - paper
  - _self_
family: noisy_tv
uncontrollable: noisy_tv
tv_domain: humanoid
tv_task: run
gain: 1.0
