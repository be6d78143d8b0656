"""The paper's input mask (§4) in its four routings, and MaDi's state-conditioned masker.

The input mask: ``mask=critic|actor|separate|shared``, with the sigmoid gates of the paper or
stochastic gates (``mask=stg``); ``mask=none`` is the base :class:`~absmask_rl.methods.base.Method`.

- ``none``: no mask (the "Full" baseline, -D; the oracle, -O, with ``distractors=none``).
- ``critic``: one mask, trained by the critic loss; the actor sees it detached (-C).
- ``actor``: one mask, trained by the actor loss; the critics see it detached (-A).
- ``separate``: an actor mask and a critic mask, each trained by its own loss (-AC).
- ``shared``: one mask trained by both losses (the ablation that degenerates for SAC, §5.2).

``gate=sigmoid``: ``alpha = sigmoid(temperature * phi)`` (:class:`~absmask_rl.modules.mask.InputMask`);
``gate=stg``: stochastic gates of ``sigma`` with ``lam`` times their expected number of open gates
added to the loss that trains them (:class:`~absmask_rl.modules.mask.StochasticGates`, SAC and
TD3: their updates sample the gates). The routing is :func:`~absmask_rl.modules.routing.routed`'s,
the same function an agent outside this package uses.

MaDi (Grooten et al. 2023), the paper's -M baseline, for states (``mask=madi``): a
*state-conditioned* mask ``s_tilde = M(s) * s`` with ``M(s)`` in ``[0, 1]^d``, where the paper's
mask is one learnable gate per input whatever the state. As in MaDi, the masker is trained by the
critic loss only; the actor acts on ``M(s).detach() * s``; the critics, their targets and the actor
all apply the same current masker. MaDi's own masker is a small convolutional net on pixels (one
gate per pixel); on states it is an MLP on the full observation with a sigmoid output, one gate per
input (:class:`Masker`). Its parameters are the ``"madi"`` mask's, stepped by the critic's Adam in
a parameter group of their own when ``mask.lr`` differs from the critic's (Adam is elementwise, so
a group of the critic's optimizer is the separate Adam of MaDi with the same hyperparameters), and
each network sees it through a :class:`MaskerInput` view. Because the gate depends on the state,
what is logged as its ``alpha`` is the mean gate over the states it gated (:class:`GateRecord`):
the evaluation's states for ``evaluations.csv``, the sampled batches' for the training logs, with
the spread across states beside it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

import torch
from torch import Tensor, nn

from absmask_rl.methods.base import Method, MethodContext
from absmask_rl.methods.configs import InputMaskConfig, MaDiConfig
from absmask_rl.modules.mask import InputMask, StochasticGates
from absmask_rl.modules.networks import activation_class
from absmask_rl.modules.routing import Routed, routed
from absmask_rl.modules.seed_batched import SeedBatchedMLP


class InputMaskMethod(Method):
    """One learnable gate per (seed, input), routed as ``mode`` says
    (:data:`~absmask_rl.modules.routing.ROUTINGS`)."""

    Config = InputMaskConfig

    def __init__(self, config: InputMaskConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        names = ["actor", "critic"] if config.mode == "separate" else [config.mode]
        for name in names:
            self.masks[name] = self._new_mask()
        gates = tuple(self.masks.values())
        self.routed = routed(gates if config.mode == "separate" else gates[0], config.mode)

    def _new_mask(self) -> InputMask:
        c, ctx = self.config, self.context
        if c.gate == "stg":
            return StochasticGates(ctx.n_inputs, c.sigma, c.lam, c.init, ctx.n_seeds).to(ctx.device)
        return InputMask(ctx.n_inputs, c.temperature, c.init, ctx.n_seeds).to(ctx.device)


class MaDi(Method):
    """The masker, trained by the critic loss (a :class:`~absmask_rl.modules.routing.Routed` of
    its two :class:`MaskerInput` views); its recorded gates are those its actor view applied."""

    Config = MaDiConfig

    def __init__(self, config: MaDiConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        n = context.n_inputs
        act = activation_class(config.activation)
        self.masks[NAME] = masker = Masker(n, config.hidden_sizes, act, context.generators, context.device)
        self.records = {w: GateRecord(masker.n_seeds, n) for w in WINDOWS}
        self.routed = Routed(MaskerInput(masker, True), MaskerInput(masker, detach=False), "critic")

    @contextmanager
    def inside(self, what: str, arg: Any = None) -> Iterator[None]:
        """``"recording"``: the actor's view adds the gates it applies to ``arg``'s record. Only
        the actor's view records: TorchRL calls the critics under ``vmap``, where a side effect
        cannot leave the function, and the actor gates the same states (the sampled observations
        and next observations) outside it."""
        with ExitStack() as stack:
            stack.enter_context(super().inside(what, arg))
            if what == "recording":
                stack.enter_context(self.routed.actor.recording(self.records[arg]))
            yield

    def scores(self, window: str = "train", reset: bool = False) -> tuple[dict, dict]:
        """The mean gate over the states of ``window`` since it was last reset, and their spread."""
        record = self.records[window]
        gates, spreads = {NAME: record.mean()}, {NAME: record.spread()}
        if reset:
            record.reset()
        return gates, spreads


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

    ``active``: the :class:`GateRecord` its gates are added to, while :meth:`recording`.
    """

    def __init__(self, masker: Masker, detach: bool) -> None:
        super().__init__()
        object.__setattr__(self, "mask", masker)
        self.detach = detach
        self.active: GateRecord | None = None

    @contextmanager
    def recording(self, record: GateRecord) -> Iterator[None]:
        self.active = record
        try:
            yield
        finally:
            self.active = None

    @contextmanager
    def detached(self) -> Iterator[None]:
        """As :meth:`~absmask_rl.modules.mask.MaskedInput.detached`: inside, the masker is read
        detached (the critic of an actor loss)."""
        before, self.detach = self.detach, True
        try:
            yield
        finally:
            self.detach = before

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
