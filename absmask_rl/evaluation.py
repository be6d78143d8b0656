"""Deterministic evaluation on a separate env with its own distractors (§5.1, "Evaluation Protocol").

The evaluation env is a batch of ``episodes`` DMC envs sharing one set of distractor parameters,
drawn independently of training; with ``resample_distractors`` a fresh set is drawn before every
evaluation after the first, as in the paper's released code. All episodes run in lockstep, so the
policy is called once per step for the whole batch. ``before_each`` runs before every evaluation
(PPO loads the training env's observation-normalisation statistics into the evaluation env).
"""

from __future__ import annotations

from collections.abc import Callable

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
        before_each: Callable[[], None] | None = None,
    ) -> None:
        self.env = env
        self.distractor_generator = distractor_generator
        self.resample_distractors = resample_distractors
        self.max_steps = max_steps
        self.before_each = before_each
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
        if self.before_each is not None:
            self.before_each()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = self.env.rollout(
                self.max_steps, policy, break_when_all_done=True, auto_cast_to_device=True
            )
        done = rollout["next", "done"].squeeze(-1)
        # Each env's first episode return (the task's own reward, before any reward transform);
        # an episode cut by ``max_steps`` counts up to its last step.
        last = torch.full_like(done[..., :1], done.shape[-1] - 1, dtype=torch.long)
        first_done = torch.where(done.any(-1, keepdim=True), done.long().argmax(-1, keepdim=True), last)
        returns = rollout["next", "episode_reward"].squeeze(-1).gather(-1, first_done)
        return returns.reshape(-1)
