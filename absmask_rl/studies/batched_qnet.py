"""Independent small Q-networks of many seeds, evaluated as one batched module (§6.2).

Each seed has its own weights (PyTorch's default ``nn.Linear`` initialisation, drawn from the
seed's own generator) in the stack's :class:`SeedBatchedMLP`: a layer is one ``baddbmm`` over the
seed dimension, so no weight or gradient is shared between seeds and Adam, being elementwise, keeps
them independent too. Running the seeds as a batch is what makes the full Study B budget (1.2M DQN
updates) fit in minutes on a CPU.

With ``mask=True`` the input first goes through the foundation's :class:`InputMask`
(``alpha = sigmoid(temperature * phi)``, ``phi = 0`` at start), one row of gates per seed. The
mask is part of the Q-network, so DQN's target network carries a copy of it that the hard target
update refreshes, as in the released code (the SAC stack instead shares the online mask with its
target critics).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from absmask_rl.modules.mask import InputMask
from absmask_rl.modules.networks import SeedBatchedMLP


class SeedBatchedQNet(nn.Module):
    """``n_seeds`` ReLU MLPs ``n_inputs -> hidden... -> n_actions``; input ``(S, ..., n_inputs)``."""

    def __init__(
        self,
        n_inputs: int,
        n_actions: int,
        hidden: Sequence[int],
        weight_generators: Sequence[torch.Generator],
        mask: bool = False,
        temperature: float = 1.0,
    ) -> None:
        super().__init__()
        self.n_seeds, self.n_inputs = len(weight_generators), n_inputs
        self.mlp = SeedBatchedMLP(n_inputs, n_actions, hidden, nn.ReLU, weight_generators)
        self.mask = InputMask(n_inputs, temperature, n_seeds=self.n_seeds) if mask else None

    def alpha(self) -> Tensor | None:
        """The gates ``(S, n_inputs)``, or ``None`` without a mask."""
        return None if self.mask is None else self.mask.alpha()

    def forward(self, x: Tensor) -> Tensor:
        return self.mlp(x if self.mask is None else self.mask(x))
