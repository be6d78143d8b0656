"""Deterministic evaluation on a separate env with its own distractors (§5.1, "Evaluation Protocol").

The evaluation env is a batch of ``episodes`` DMC envs sharing one set of distractor parameters,
drawn independently of training; with ``resample_distractors`` a fresh set is drawn before every
evaluation after the first, as in the paper's released code. All episodes run in lockstep, so the
policy is called once per step for the whole batch.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModuleBase
from torch import Tensor
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from absmask_rl.envs.dmc import distractor_transform


class Evaluator:
    def __init__(
        self,
        env: TransformedEnv,
        distractor_generator: torch.Generator,
        resample_distractors: bool,
        max_steps: int,
    ) -> None:
        self.env = env
        self.distractor_generator = distractor_generator
        self.resample_distractors = resample_distractors
        self.max_steps = max_steps
        self.count = 0

    @property
    def episodes(self) -> int:
        return max(1, self.env.batch_size.numel())

    @torch.no_grad()
    def __call__(self, policy: TensorDictModuleBase) -> Tensor:
        """Return of each of ``episodes`` deterministic episodes (one float per episode)."""
        if self.resample_distractors and self.count > 0:
            distractor_transform(self.env).resample(self.distractor_generator)
        self.count += 1
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = self.env.rollout(
                self.max_steps, policy, break_when_all_done=True, auto_cast_to_device=True
            )
        done = rollout["next", "done"].squeeze(-1)
        # The return of each env's first episode: rewards up to and including its first done.
        before_first_done = (done.long().cumsum(-1) - done.long()) == 0
        reward = rollout["next", "reward"].squeeze(-1)
        return (reward * before_first_done).sum(-1).reshape(-1)
