"""``distractors.projection=true``: the networks see ``y = A [s; n]``, a random orthogonal mixing
of the task's inputs and the distractors, one matrix per seed (the "random projection" setup that
stays hard for state abstraction in the metric-learning study, RLC 2025).

A negative control for an input mask: every input is a mixture, so no per-input gate can keep the
task and drop the distractors (the inputs are labelled ``mixed[i]`` and the gates' AUROC is not
defined). ``A`` is orthogonal (the Q factor of a Gaussian matrix, signs fixed), so it is full rank
with condition number 1 and keeps the inputs' scale. It is part of the observation function, not
a distractor parameter: the training and evaluation envs of a seed share it (drawn from the seed's
``world`` stream), and :meth:`Projection.unmix` gives the probe the unmixed inputs.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs import Transform


def random_orthogonal(dim: int, generator: torch.Generator) -> Tensor:
    """A ``[dim, dim]`` orthogonal matrix, Haar-distributed (QR of a Gaussian, R's signs fixed)."""
    q, r = torch.linalg.qr(torch.randn((dim, dim), generator=generator, dtype=torch.float64))
    return (q * torch.sign(torch.diagonal(r))).float()


class Projection(Transform):
    """``observation <- A_g observation`` for the sub-envs of seed group ``g``."""

    def __init__(self, matrices: Sequence[Tensor], in_key: str = "observation") -> None:
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.register_buffer("matrices", torch.stack(list(matrices)))  # [G, D, D]
        self.register_buffer("_transposed", self.matrices.transpose(1, 2).contiguous(), persistent=False)

    def mix(self, x: Tensor) -> Tensor:
        g = self.matrices.shape[0]
        shape = x.shape
        return torch.bmm(x.reshape(g, -1, shape[-1]), self._transposed).reshape(shape)

    def unmix(self, y: Tensor) -> Tensor:
        """The inverse of :meth:`mix` (``A`` is orthogonal: ``A^-1 = A^T``)."""
        g = self.matrices.shape[0]
        shape = y.shape
        return torch.bmm(y.reshape(g, -1, shape[-1]), self.matrices).reshape(shape)

    def _apply_transform(self, obs: Tensor) -> Tensor:
        return self.mix(obs)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)
