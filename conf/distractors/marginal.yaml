# Marginal-matched noise: each uncontrollable input is an i.i.d. draw from the empirical marginal of
# one of the task's own relevant inputs (recorded once per experiment from marginal_frames
# random-action steps), so neither scale nor range tells it apart (after Grooten et al.'s noise
# features, bramgrooten/automatic-noise-filtering).
defaults:
  - paper
  - _self_
family: marginal
uncontrollable: marginal
marginal_frames: 2000
gain: 1.0
