"""MaDi (Grooten et al. 2023), the paper's -M baseline, for state observations: ``mask=madi``.

MaDi learns a *state-conditioned* mask, ``s_tilde = M(s) * s`` with ``M(s)`` in ``[0, 1]^d``, where
the paper's mask (:mod:`absmask_rl.modules.mask`) is one learnable gate per input whatever the
state. As in MaDi, the masker is trained by the critic loss only; the actor acts on
``M(s).detach() * s``; the critics, their targets and the actor all apply the same current masker.
MaDi's own masker is a small convolutional net on pixels (one gate per pixel); on states it is an
MLP on the full observation with a sigmoid output, one gate per input (:class:`Masker`).

The method (:mod:`absmask_rl.methods.madi`) treats it as another mask: its parameters are
the ``"madi"`` mask's, stepped by the critic's Adam in a parameter group of their own when
``mask.lr`` differs from the critic's (Adam is elementwise, so a group of the critic's optimizer
is the separate Adam of MaDi with the same hyperparameters), and each network sees it through a
:class:`MaskerInput` view. Because the gate depends on the state, what is logged as its
``alpha`` is the mean gate over the states it gated (:class:`GateRecord`): the evaluation's
states for ``evaluations.csv``, the sampled batches' for the training logs, with the spread
across states beside it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from absmask_rl.modules.seed_batched import SeedBatchedMLP

NAME = "madi"
WINDOWS = ("train", "eval")


class Masker(nn.Module):
    """``M(s) = sigmoid(MLP(s))``, one gate per input, K seeds' independent maskers in one
    seed-batched MLP (seed ``k`` initialised from ``generators[k]``). Inputs ``[K, ..., n]`` or
    seed-major ``[K * M, n]``; the gates have the input's shape."""

    def __init__(
        self,
        n_inputs: int,
        hidden_sizes: Sequence[int],
        activation_class: type[nn.Module],
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.net = SeedBatchedMLP(n_inputs, n_inputs, hidden_sizes, activation_class, generators, device)

    @property
    def n_seeds(self) -> int:
        return self.net.n_seeds

    def forward(self, x: Tensor) -> Tensor:
        return torch.sigmoid(self.net(x))


class GateRecord:
    """Per-seed running sums of the gates of the states seen: their mean gate per input and their
    spread across states (mean over inputs of the per-input standard deviation). Kept on the
    gates' device, read only when logged (no host sync per update)."""

    def __init__(self, n_seeds: int, n_inputs: int) -> None:
        self.n_seeds, self.n_inputs = n_seeds, n_inputs
        self.reset()

    def reset(self) -> None:
        self._sum: Tensor | float = 0.0
        self._sum_sq: Tensor | float = 0.0
        self.count = 0

    def add(self, gates: Tensor) -> None:
        g = gates.detach().float().reshape(self.n_seeds, -1, self.n_inputs)
        if self.count == 0:  # allocated once per window, then summed in place (see monitor.py)
            self._sum, self._sum_sq = g.sum(1).double(), g.square().sum(1).double()
        else:
            self._sum.add_(g.sum(1))
            self._sum_sq.add_(g.square().sum(1))
        self.count += g.shape[1]

    def mean(self) -> Tensor | None:
        """``[K, n]`` mean gate per input, ``None`` if no state was seen."""
        return None if self.count == 0 else (self._sum / self.count).float()

    def spread(self) -> Tensor | None:
        """``[K]``: mean over inputs of the gate's standard deviation across the states seen."""
        if self.count == 0:
            return None
        mean = self._sum / self.count
        variance = (self._sum_sq / self.count - mean.square()).clamp_min(0.0)
        return variance.sqrt().mean(-1).float()


class MaskerInput(nn.Module):
    """``M(s) * s`` (or ``M(s).detach() * s``): the masker's view for one network. Like
    :class:`~absmask_rl.modules.mask.MaskedInput` it does not register the masker (no functional
    copies, no lagging target copy).

    ``records``: the actor's view keeps a :class:`GateRecord` per window (``"train"``: the
    updates, ``"eval"``: the evaluations), filled while the method's ``recording`` makes one
    ``active``. Only the actor's view records: TorchRL calls the critics under ``vmap``, where a
    side effect cannot leave the function, and the actor gates the same states (the sampled
    observations and next observations) outside it.
    """

    def __init__(self, masker: Masker, detach: bool, records: dict[str, GateRecord] | None = None) -> None:
        super().__init__()
        object.__setattr__(self, "mask", masker)
        self.detach = detach
        self.records = records or {}
        self.active: GateRecord | None = None

    def apply(self, x: Tensor) -> Tensor:
        gates = self.mask(x)
        if self.active is not None:
            self.active.add(gates)
        if self.detach:
            gates = gates.detach()
        return x * gates

    forward = apply

    def extra_repr(self) -> str:
        return f"detach={self.detach}"
