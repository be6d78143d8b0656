"""DeepMind Control Suite envs with distractors. Importing the package prepares MuJoCo (headless
renderer, quiet logs: :mod:`absmask_rl.envs.headless`) before any module imports dm_control."""

from absmask_rl.envs.headless import configure

configure()
