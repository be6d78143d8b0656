"""A task of your own: a Gymnasium env registered by your module, trained with distractors.

A point in the plane moves by its action (``a`` in ``[-1, 1]^2``, times 0.05) towards a goal
drawn at each reset; the reward is minus the distance; an episode is 100 steps. Importing this
module registers ``PointMass-v0``; Gymnasium's ``module:EnvId`` form imports it for you, from
the installed packages or PYTHONPATH (never the current directory), so from this directory:

    PYTHONPATH=. absmask-run task=gym task.id=point_mass:PointMass-v0 eval.interval=1000

(or ``plugins=[point_mass] task=gym task.id=PointMass-v0``). The observation's inputs are
labelled ``relevant:observation[i]``, the distractors are appended after them.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces


class PointMass(gymnasium.Env):
    def __init__(self) -> None:
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.position, self.goal]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # self.np_random: the stream absmask-rl seeds and checkpoints
        self.position = self.np_random.uniform(-1, 1, 2)
        self.goal = self.np_random.uniform(-1, 1, 2)
        return self._obs(), {}

    def step(self, action):
        self.position = np.clip(self.position + 0.05 * np.clip(action, -1, 1), -1.5, 1.5)
        reward = -float(np.linalg.norm(self.position - self.goal))
        return self._obs(), reward, False, False, {}


if "PointMass-v0" not in gymnasium.registry:
    gymnasium.register("PointMass-v0", entry_point=PointMass, max_episode_steps=100)
