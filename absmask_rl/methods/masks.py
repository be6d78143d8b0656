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

Group lasso on the first layer's input columns (``mask=group_lasso``): no gate, a sparsity
prior on the weights instead.

The actor's first layer gets ``lambda * sum_j ||W[:, j]||_2`` added to the actor loss, each Q net's
first layer the same to the critic loss, ``j`` running over the observation's inputs (a critic's
action inputs are not penalised, as no mask gates them). A column driven to zero removes its
input from the network, which is what an input mask's closed gate does.

Plain subgradient, not a proximal step, because the networks are trained by Adam: a proximal
step (group soft-thresholding by ``lr * lambda`` after each step) solves the penalised problem
for plain gradient descent, and under Adam's per-coordinate step sizes its threshold no longer
matches the step taken, so where it zeroes a column would depend on Adam's state rather than on
``lambda``. As a term of the loss, the penalty goes through the same optimizer, seed batch,
gradient clipping and checkpoint as every other loss term, with nothing to add for exact resume.
The cost: columns shrink towards zero but do not reach it exactly (torch's norm has gradient 0 at
0, a valid subgradient, so a zero column is not pushed away). The relevance score of an input is
its column norm, scaled to [0, 1] by the largest one of that network and seed; the AUROC depends
only on its order.

Standardised inputs (``mask.scale=standardised``, the default): the networks read
``(x_j - m_j) / sd_j`` (:class:`StandardisedInput`), and the penalty and the scores are the plain
column norms of those networks. This is the group-lasso literature's convention, which
standardises each group before penalising it (Yuan & Lin 2006 orthonormalise each group; Simon &
Tibshirani 2012 on why the penalty must see the scale; glmnet and grpreg standardise the
predictors), and the one form invariant from the first update: scaling (or shifting) an input
changes nothing the networks see, so every column starts equal in standardised units. ``m`` and
``sd`` are measured once, on the first update's batch (the random warm-up's frames), and then
fixed, as TorchRL's ``ObservationNorm.init_stats`` fixes its statistics: a network whose input
changed its units at every update would chase them.

Weighted (``mask.scale=std``): the networks read the raw inputs and each column's norm is weighted
by its input's batch standard deviation, ``lambda * sum_j sd_j ||W[:, j]||_2``, and so is its
relevance score: the same penalty written on the raw weights (the standardised network's weights
are ``sd_j W[:, j]``). Multiplying input ``j`` by ``c_j`` and its column by ``1 / c_j`` (the same
network) changes neither the penalty nor the scores, but the start is not invariant: every raw
column starts at the same norm, so the weighted score starts as ``sd_j`` (docs "Baselines",
"Group lasso"). Unweighted (``mask.scale=none``), the penalty's subgradient has the same size on
every column while the loss's gradient grows with the input's magnitude, so a large input keeps
its column and a small one loses it: the scores rank the inputs by scale, not relevance (the
cheetah's task inputs are small, the distractors are not).

Through the protocol: ``on("attach")`` finds the actor's and the Q nets' first-layer
weights among the TorchRL loss's functional parameters (the tensors the optimizers step) and adds
``lam * sum_j ||W[:, j]||_2`` to the loss that trains each; the relevance scores are the column
norms over the largest, per network. By default (``mask.scale=standardised``) the actor and the
critics read standardised inputs: one
:class:`StandardisedInput` view, measured by
``on("before_critic")`` on the first update's batch (per seed: a seed's units never see
another's inputs), then fixed and checkpointed with its flag. Under ``mask.scale=std`` the
networks read raw inputs, ``on("before_critic")`` measures ``sd_j`` on every update's batch, and the
penalty and scores weight column ``j`` by it; the last batch's ``sd`` is checkpointed, so a
resumed run records the scores it would have.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor, linalg, nn

from absmask_rl.methods.base import Method, MethodContext, Reads, view_reads
from absmask_rl.methods.configs import GroupLassoConfig, InputMaskConfig, MaDiConfig
from absmask_rl.modules.mask import (
    InputMask,
    MaskedInput,
    StochasticGates,
    setting,
)
from absmask_rl.modules.networks import SeedBatchedMLP, activation_class
from absmask_rl.modules.routing import Routed, routed


class InputMaskMethod(Method):
    """One learnable gate per (seed, input), routed as the config's ``route`` says
    (:data:`~absmask_rl.modules.routing.ROUTINGS`); each mask is named for its routing (``critic``,
    ``actor`` and ``critic`` for ``separate``, ...), the names its gates are recorded under."""

    Config = InputMaskConfig

    def __init__(self, config: InputMaskConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        route = config.route
        names = ["actor", "critic"] if route == "separate" else [route]
        for name in names:
            if config.gate == "stg":
                mask = StochasticGates(
                    context.n_inputs, config.sigma, config.lam, config.init, context.n_seeds
                )
            else:
                mask = InputMask(context.n_inputs, config.temperature, config.init, context.n_seeds)
            self.masks[name] = mask.to(context.device)
        gates = tuple(self.masks.values())
        self.routed = routed(gates if route == "separate" else gates[0], route)


class MaDi(Method):
    """The masker, trained by the critic loss (a :class:`~absmask_rl.modules.routing.Routed` of
    its two :class:`MaskerInput` views); its recorded gates are those its actor view applied."""

    Config = MaDiConfig

    def __init__(self, config: MaDiConfig, context: MethodContext) -> None:
        super().__init__(config, context)
        n = context.n_inputs
        act = activation_class(config.activation)
        net = SeedBatchedMLP(n, n, config.hidden_sizes, act, context.generators, context.device)
        self.masks[NAME] = masker = Masker(net)
        self.records = {w: GateRecord(context.n_seeds, n) for w in WINDOWS}
        self.routed = Routed(MaskerInput(masker, True), MaskerInput(masker, detach=False), "critic")

    @contextmanager
    def inside(self, what: str, arg: Any = None) -> Iterator[None]:
        """``"recording"``: the actor's view adds the gates it applies to ``arg``'s record. Only
        the actor's view records: TorchRL calls the critics under ``vmap``, where a side effect
        cannot leave the function, and the actor gates the same states (the sampled observations
        and next observations) outside it."""
        with super().inside(what, arg), ExitStack() as stack:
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
    """``M(s) = sigmoid(net(s))``, one gate per input, K seeds' independent maskers in one
    seed-batched MLP ``net`` of ``n -> n`` (seed ``k`` initialised from its own generator). Inputs
    ``[K, ..., n]`` or seed-major ``[K * M, n]``; the gates have the input's shape."""

    def __init__(self, net: SeedBatchedMLP) -> None:
        super().__init__()
        self.net = net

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


class MaskerInput(MaskedInput):
    """``M(s) * s`` (or ``M(s).detach() * s``): the masker's view for one network. As a
    :class:`~absmask_rl.modules.mask.MaskedInput` (whose ``detach`` and ``detached`` it shares),
    it does not register the masker (no functional copies, no lagging target copy).

    ``active``: the :class:`GateRecord` its gates are added to, while :meth:`recording`.
    """

    def __init__(self, masker: Masker, detach: bool) -> None:
        super().__init__(masker, detach)
        self.active: GateRecord | None = None

    def recording(self, record: GateRecord) -> AbstractContextManager[None]:
        return setting(self, "active", record)

    def apply(self, x: Tensor) -> Tensor:
        gates = self.mask(x)
        if self.active is not None:
            self.active.add(gates)
        if self.detach:
            gates = gates.detach()
        return x * gates

    forward = apply


FIRST_WEIGHT = ("layers", "0", "weight")  # the first SeedBatchedLinear of a loss's network


def first_layer_weight(params: TensorDictBase) -> Tensor:
    """The first layer's weight among a TorchRL loss module's functional ``params`` (the tensor
    the optimizer steps): ``[K, in, out]`` for an actor, ``[num_q, K, in, out]`` for stacked Q nets."""
    for key, value in params.items(True, True):
        if isinstance(key, tuple) and key[-3:] == FIRST_WEIGHT:
            return value
    raise KeyError(f"no first-layer weight ({'.'.join(FIRST_WEIGHT)}) in {list(params.keys(True, True))}")


def column_norms(weight: Tensor, n_inputs: int) -> Tensor:
    """``||W[:, j]||_2`` of the first ``n_inputs`` input columns, per seed: ``[K, n_inputs]`` for an
    actor's ``[K, in, out]``, ``[num_q, K, n_inputs]`` for stacked Q nets."""
    return linalg.vector_norm(weight[..., :n_inputs, :], dim=-1)


def input_scale(observation: Tensor) -> Tensor:
    """``[K, n]``: each input's standard deviation over a ``[K, B, n]`` batch, per seed (a
    constant input's is 0: it carries nothing, and its column goes unpenalised)."""
    return observation.detach().float().std(dim=-2, correction=0)


class StandardisedInput(nn.Module):
    """The view prepended to the actor and every critic under ``mask.scale=standardised``:
    ``(x - mean[k]) / sd[k]`` for seed ``k``'s rows, ``x`` being ``[K, ..., n]`` or seed-major
    ``[K * M, n]`` as for a gate (:func:`absmask_rl.modules.mask.gate`).

    Its ``mean`` and ``sd`` (``[K, n]``) are held outside ``nn.Module`` registration, as an input
    mask's view holds its mask: TorchRL's losses would otherwise copy them into each Q net's
    functional parameters and its Polyak target, which would never see the measured values. Nothing
    in it is trained (``detach``: nothing for an actor loss to detach).
    """

    detach = True

    def __init__(self, n_seeds: int, n_inputs: int, device: torch.device | str = "cpu") -> None:
        super().__init__()
        object.__setattr__(self, "mean", torch.zeros(n_seeds, n_inputs, device=device))
        object.__setattr__(self, "sd", torch.ones(n_seeds, n_inputs, device=device))

    def measure(self, observation: Tensor) -> None:
        """Set the moments from a ``[K, B, n]`` batch, in place (the views read them live): each
        input's mean and standard deviation per seed, a constant input's deviation taken as 1 (it
        carries nothing to rescale)."""
        sd = input_scale(observation)
        self.mean.copy_(observation.detach().float().mean(dim=-2))
        self.sd.copy_(torch.where(sd > 0, sd, torch.ones_like(sd)))

    def apply(self, x: Tensor) -> Tensor:
        k, n = self.mean.shape
        mean, sd = self.mean.to(x.dtype), self.sd.to(x.dtype)
        if x.ndim == 2 and x.shape[0] == k:
            return (x - mean) / sd
        return ((x.reshape(k, -1, n) - mean.unsqueeze(1)) / sd.unsqueeze(1)).reshape(x.shape)

    forward = apply

    def extra_repr(self) -> str:
        n_seeds, n_inputs = self.mean.shape
        return f"n_seeds={n_seeds}, n_inputs={n_inputs}"


def penalty(weight: Tensor, n_inputs: int, lam: float, scale: Tensor | None = None) -> Tensor:
    """``[K]``: ``lambda * sum_j sd_j ||W[:, j]||_2`` (``scale``: ``[K, n]`` standard deviations;
    ``None``: 1), summed over the Q nets of a stacked critic."""
    norms = column_norms(weight, n_inputs)
    if scale is not None:
        norms = norms * scale.to(norms.dtype)
    per_seed = norms.sum(-1)
    return lam * (per_seed if weight.ndim == 3 else per_seed.sum(0))


def relevance(weight: Tensor, n_inputs: int, scale: Tensor | None = None) -> Tensor:
    """``[K, n_inputs]`` in [0, 1]: each input's column norm (over every Q net of a stacked critic),
    times its standard deviation (``scale``, ``[K, n]``; ``None``: 1), over the seed's largest."""
    norms = column_norms(weight, n_inputs).detach()
    if weight.ndim == 4:
        norms = linalg.vector_norm(norms, dim=0)
    if scale is not None:
        norms = norms * scale.to(norms.dtype)
    return norms / norms.amax(-1, keepdim=True).clamp_min(1e-12)


class GroupLasso(Method):
    """The penalties and scores of the first layers' columns; under ``scale=standardised`` the
    inputs' moments (``input_mean``, ``input_sd``, ``input_measured``), under ``scale=std`` the
    last batch's ``input_scale``: its buffers, so its state."""

    Config = GroupLassoConfig

    def __init__(self, config: GroupLassoConfig, context) -> None:
        super().__init__(config, context)
        self._weights: dict[str, Tensor] = {}  # loss -> its network's first-layer weight
        shape = (context.n_seeds, context.n_inputs)
        self.scale = None
        self.inputs = None
        self.measured = False  # a Python flag: no host sync on the update's hot path
        if config.scale == "std":  # ones until the first batch: the unweighted scores
            self.register_buffer("input_scale", torch.ones(shape, device=context.device))
            self.scale = self.input_scale
        if config.scale == "standardised":
            self.inputs = StandardisedInput(*shape, device=context.device)
            self.register_buffer("input_mean", self.inputs.mean)
            self.register_buffer("input_sd", self.inputs.sd)
            self.register_buffer(
                "input_measured", torch.zeros(shape[0], dtype=torch.bool, device=context.device)
            )
            self.register_load_state_dict_post_hook(GroupLasso._loaded)

    def _loaded(self, incompatible) -> None:
        self.measured = bool(self.input_measured.all())  # once, at load: not on the hot path

    def reads(self, network: str, obs_dim: int) -> Reads:
        return view_reads(network, self.inputs, obs_dim)  # None: the observation as it is

    def on_attach(self, loss: nn.Module) -> None:
        self._weights = {
            "actor": first_layer_weight(loss.actor_network_params),
            "critic": first_layer_weight(loss.qvalue_network_params),
        }

    def on_before_critic(self, batch: TensorDictBase) -> None:
        if self.scale is not None:
            self.scale.copy_(input_scale(batch.get("observation")))  # in place: live state
        elif self.inputs is not None and not self.measured:
            self.inputs.measure(batch.get("observation"))
            self.input_measured.fill_(True)
            self.measured = True

    def loss_terms(self, loss: str, batch: TensorDictBase | None = None) -> dict[str, Tensor]:
        if loss not in self._weights:
            return {}
        return {loss: penalty(self._weights[loss], self.context.n_inputs, self.config.lam, self.scale)}

    def scores(self, window: str = "train", reset: bool = False) -> tuple[dict, dict]:
        """Each network's column norms over its largest (``actor``, ``critic``)."""
        n = self.context.n_inputs
        return {name: relevance(w, n, self.scale).detach() for name, w in self._weights.items()}, {}
