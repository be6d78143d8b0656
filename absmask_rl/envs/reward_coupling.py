"""``distractors.reward_coupling=c``: uncontrollable distractors that add to the reward,
``r' = r + c * g(x)`` with ``g(x)`` the mean over the uncontrollable inputs of ``x_k - mu_k``.

With temporally correlated inputs (``reward_coupled`` uses Ornstein-Uhlenbeck noise) the term is
predictable from the current inputs, so the distractors become relevant for value prediction
while no action changes them: irrelevant for control. A limit case for "task-irrelevant".
The transform comes after TorchRL's ``RewardSum``, so ``episode_reward`` (the evaluation return)
stays the task's own return; the agent trains on ``r'``.
"""

from __future__ import annotations

import weakref

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

from absmask_rl.envs.distractors import Distractors


class RewardCoupling(Transform):
    """Adds ``coupling * distractors.deviation()`` to ``reward`` at every step."""

    def __init__(self, distractors: Distractors, coupling: float) -> None:
        super().__init__(in_keys=["reward"], out_keys=["reward"])
        self.coupling = float(coupling)
        self._distractors = weakref.ref(distractors)  # not a submodule: the env owns it

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get("reward")
        term = self._distractors().deviation().view(reward.shape)
        next_tensordict.set("reward", torch.add(reward, term, alpha=self.coupling))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset
