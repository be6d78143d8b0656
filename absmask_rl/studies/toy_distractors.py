"""The toy MDP's distractors, one independent set of constants per seed (§6.2, Eq. 3-4).

The constants come from the paper family's kinds
(:func:`~absmask_rl.envs.distractors.transform.draw_parameters`) with ``weight_high=0.5``
(``W ~ U(0, 1/2)`` for the scalar action, ``b, mu ~ U(1, 2)``,
``delta = 1``), and the values follow the foundation's ``Distractors`` transform: ``x_con = W a + b``
after a step, ``x_con ~ U(b - 1, b + 1)`` at reset, ``x_unc ~ U(mu - delta, mu + delta)`` always.

Why not the ``Distractors`` transform itself: all sub-envs of a batched env share its one set of
constants, while the seeds batched here are separate experiments that each need their own; and it
reads a float action of size ``|A|``, whereas the DQN acts with one-hot or index actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from absmask_rl.envs.distractors.family import PAPER_OPTIONS, DistractorFamily
from absmask_rl.envs.distractors.transform import draw_parameters
from absmask_rl.studies.seeds import generators

TOY_FAMILY = DistractorFamily(options={**PAPER_OPTIONS, "weight_high": 0.5})


@dataclass(frozen=True)
class SeedDistractors:
    """``W`` (S, n_con), ``b`` (S, n_con), ``mu`` (S, n_unc), ``delta`` (S, n_unc) for S seeds."""

    weight: Tensor
    bias: Tensor
    mean: Tensor
    delta: Tensor

    @classmethod
    def sample(
        cls, seeds: Sequence[int], n_controllable: int, n_uncontrollable: int, stream: str = "distractors"
    ) -> SeedDistractors:
        """Draw each seed's constants from that seed's own generator."""
        kinds = TOY_FAMILY.kinds(n_controllable, n_uncontrollable, action_dim=1, relevant_dim=1)
        params = [draw_parameters(kinds, g) for g in generators(seeds, stream)]

        def stacked(name: str, n: int) -> Tensor:
            return torch.stack([p[name] for p in params]) if n else torch.zeros(len(params), 0)

        return cls(
            weight=stacked("weight", n_controllable)[..., 0]
            if n_controllable
            else torch.zeros(len(params), 0),
            bias=stacked("bias", n_controllable),
            mean=stacked("mean", n_uncontrollable),
            delta=stacked("delta", n_uncontrollable),
        )

    @property
    def n_controllable(self) -> int:
        return self.bias.shape[-1]

    @property
    def n_uncontrollable(self) -> int:
        return self.mean.shape[-1]

    @property
    def n_distractors(self) -> int:
        return self.n_controllable + self.n_uncontrollable

    def uncontrollable(self, u: Tensor) -> Tensor:
        """``U(mu - delta, mu + delta)`` from uniforms ``u`` in [0, 1) of shape (S, n_unc)."""
        return self.mean - self.delta + 2 * self.delta * u

    def at_reset(self, u_con: Tensor, u_unc: Tensor) -> Tensor:
        """Distractors of a first observation: ``x_con ~ U(b - 1, b + 1)``."""
        return torch.cat([self.bias - 1 + 2 * u_con, self.uncontrollable(u_unc)], -1)

    def after_step(self, action: Tensor, u_unc: Tensor) -> Tensor:
        """Distractors after taking ``action`` (S,): ``x_con = W a + b``."""
        x_con = torch.addcmul(self.bias, self.weight, action.to(self.weight.dtype).unsqueeze(-1))
        return torch.cat([x_con, self.uncontrollable(u_unc)], -1)

    def at_evaluation(self) -> Tensor:
        """The fixed distractors of the evaluation inputs: ``b`` (``a = 0``) and ``mu`` (mean)."""
        return torch.cat([self.bias, self.mean], -1)
