"""DeepMind Control Suite and Gymnasium MuJoCo envs with distractors. Importing the package
changes nothing in the process: the entry points (``run.py``, ``evaluate.py``) prepare MuJoCo
(headless renderer, quiet logs: :func:`absmask_rl.envs.headless.configure`) before dm_control is
imported; code that uses the envs elsewhere sets ``MUJOCO_GL`` itself."""
