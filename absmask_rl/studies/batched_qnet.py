"""Independent small Q-networks of many seeds, evaluated as one batched module (§6.2).

Each seed has its own weights (PyTorch's default ``nn.Linear`` initialisation,
``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``, drawn from the seed's own generator); a layer is one
``baddbmm`` over the seed dimension, so no weight or gradient is shared between seeds and Adam,
being elementwise, keeps them independent too. Running the seeds as a batch is what makes the
full Study B budget (1.2M DQN updates) fit in minutes on a CPU.

With ``mask=True`` the input first goes through the foundation's :class:`InputMask`
(``alpha = sigmoid(temperature * phi)``, ``phi = 0`` at start): a single mask holding one gate
per (seed, input) pair, read as an ``(S, 1, n_inputs)`` view. The mask is part of the Q-network,
so DQN's target network carries a copy of it that the hard target update refreshes, as in the
released code (the SAC stack instead shares the online mask with its target critics).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from absmask_rl.modules.mask import InputMask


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
        self.n_seeds = len(weight_generators)
        self.n_inputs = n_inputs
        sizes = [n_inputs, *hidden, n_actions]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)
            w, b = [], []
            for g in weight_generators:
                w.append((torch.rand(fan_out, fan_in, generator=g) * 2 - 1) * bound)
                b.append((torch.rand(fan_out, generator=g) * 2 - 1) * bound)
            # Stored as (S, fan_in, fan_out) so a layer is baddbmm(b, x, W) without a transpose.
            self.weights.append(nn.Parameter(torch.stack(w).transpose(1, 2).contiguous()))
            self.biases.append(nn.Parameter(torch.stack(b).unsqueeze(1)))
        self.mask = InputMask(self.n_seeds * n_inputs, temperature) if mask else None

    def alpha(self) -> Tensor | None:
        """The gates ``(S, n_inputs)``, or ``None`` without a mask."""
        if self.mask is None:
            return None
        return self.mask.alpha().view(self.n_seeds, self.n_inputs)

    def forward(self, x: Tensor) -> Tensor:
        lead = x.shape[:-1]
        h = x.reshape(self.n_seeds, -1, self.n_inputs)
        if self.mask is not None:
            h = h * self.alpha().unsqueeze(1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.relu(h)
        return h.reshape(*lead, -1)
