"""Seed-batched networks: K independent copies of one MLP, each layer one batched matrix product.

Why: a seed batch (``batch_seeds=K``) trains K independent agents in one process. One agent's
matrix products (batch 256 x 256 units) leave most of a CPU core or a GPU idle behind per-op
overhead; the same products for K agents in one ``baddbmm`` cost little more than one. Each seed
keeps its own weights, drawn from its own generator with PyTorch's default ``nn.Linear``
initialisation (``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and biases); no weight or
gradient is shared, and Adam, being elementwise, keeps the seeds independent.

Every parameter leads with the seed dimension (weights ``[K, in, out]``), and inputs are
``[K, ..., in]`` or, seed-major, ``[K * M, in]``. TorchRL's losses stack the Q nets in front of it
(``[num_q, K, in, out]``); lent those stacked parameters (:mod:`absmask_rl.algos.agent`), an
MLP runs all ``num_q * K`` networks at once on the same input and returns ``[num_q, K, ..., out]``.
Outputs come back in the input's dtype, so under ``torch.autocast`` only the matrix products and
activations run in low precision while losses and distributions stay in float32.

``compile=true``: ``torch.compile`` of the seed-batched networks alone, not of the losses.

Why the networks and not the update: TorchRL's losses are the design card's, and compiling them
whole was slower on a CPU core (10-25 %, docs "Benchmarks"); the networks are where the
arithmetic is. What is compiled is :func:`~absmask_rl.modules.networks.run_layers`, a pure
function of an MLP's input and parameters: the parameters TorchRL's losses lend their networks
(functional, target, detached, bf16 copies, ``[num_q, K, ...]`` stacks) are graph inputs, so
swapping them costs no recompile; a new input shape, grad mode or autocast state does (acting,
updating and evaluating each have theirs), with ``dynamic=False`` so that every graph is
specialised to its shapes. One compiled function serves every MLP of a process; its recompile
limit is raised to :data:`RECOMPILE_LIMIT` so that all of their graphs are kept (past it,
``torch.compile`` would silently run the rest eagerly).

``compile_mode`` is ``torch.compile``'s ``mode``; ``reduce-overhead`` (CUDA graphs) needs
``device=cuda`` and is not measured yet (no GPU run exists).

Actor and critic factories: seed-batched MLPs with the input mask prepended (§4, Appendix C).

Each factory returns plain TorchRL/tensordict types (``ProbabilisticActor``,
``TensorDictSequential``) so TorchRL's losses consume them directly. The MLPs are
:class:`SeedBatchedMLP`: one independent network per seed of the batch, initialised from that
seed's own generator (``generators``, one per seed, consumed in construction order: actor, then
each Q net). When a mask view is given it is the first module of the sequence and the MLP reads
its output key; the action input of a critic is never masked.

Per-seed random streams for acting (SAC, TD3, PPO), SAC's reparameterised samples and TD3's
target-policy smoothing noise.

Why not the global generator: in a seed batch every seed must draw its own noise, from its own
``exploration`` stream, so that seed ``s`` draws the same numbers whether it runs alone or in a
batch and whichever seeds run beside it. TorchRL's ``TanhNormal``, ``AdditiveGaussianModule`` and
the collector's random warm-up policy all draw one tensor for the whole batch from the global
generator. :class:`SeedNoise` keeps one generator per seed and draws each seed's slice from it
(hand-written: no library offers per-slice generators); the cost is K small draws per call.

SAC's Gaussian noise ``eps`` is an *input* of the policy, the ``noise`` entry of a tensordict, and
:class:`SeedTanhNormal` reparameterises with it (``u = loc + scale * eps``) instead of drawing: the
agent draws it per seed before each update (:class:`NoiseInput` does when acting), so the loss
itself draws nothing and a test can hand a batch and a lone seed the same noise.

TD3's target-policy smoothing noise is drawn inside ``TD3Loss.value_loss`` by ``randn_like`` from
the global generator; :class:`SmoothingNoise` at the end of TD3's actor adds each seed's own
clipped noise instead, while the agent's update holds it (TorchRL's own draw is scaled by a
``policy_noise`` of 0, so it adds nothing).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Sequence
from contextlib import AbstractContextManager, nullcontext

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import Tensor, nn
from torch import distributions as D
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import IndependentNormal, ProbabilisticActor, TanhModule, TanhNormal

from absmask_rl import compat
from absmask_rl.modules.mask import setting
from absmask_rl.modules.options import ACTIVATIONS as ACTIVATION_NAMES
from absmask_rl.modules.options import COMPILE_MODES as MODES


def linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """``x @ W + b`` per network: ``x`` is ``[E * K, N, in]`` (ensemble-major) for parameters
    ``[E, K, ...]`` lent with an ensemble dimension ``E`` in front, else ``[K, N, in]``."""
    if weight.ndim == 4:
        weight, bias = weight.flatten(0, 1), bias.flatten(0, 1)
    if weight.shape[-1] == 1 and weight.shape[0] > 1 and _plain_cpu_float(x, weight):
        return ScalarHeadLinear.apply(bias, x, weight)
    return torch.baddbmm(bias, x, weight)


def _plain_cpu_float(x: Tensor, weight: Tensor) -> bool:
    return (
        x.is_cpu
        and x.dtype == weight.dtype == torch.float32
        and not torch.is_autocast_enabled("cpu")
        and not torch.compiler.is_compiling()
    )


class ScalarHeadLinear(torch.autograd.Function):
    """``baddbmm(b, x, W)`` for a layer with one output (a critic's head, ``W``: ``[networks, in,
    1]``), whose backward does without the two batched products autograd runs.

    Why: on the CPU a batched product with a single column (``bmm`` of ``[2, 256, 256]`` by
    ``[2, 256, 1]``, and both products of its backward) ran 5-20x slower than the same arithmetic
    done otherwise (docs "Benchmarks"). The backward's input gradient is an outer product (a
    broadcast multiply: each element one product, as in ``bmm``) and its weight gradient one
    product per network; both gave autograd's bits. The forward stays ``baddbmm``: per-network
    ``addmm`` rounds differently there. Used only for float32 CPU tensors outside autocast and
    compilation (:func:`linear`)."""

    generate_vmap_rule = True

    @staticmethod
    def forward(bias: Tensor, x: Tensor, weight: Tensor) -> Tensor:
        return torch.baddbmm(bias, x, weight)

    @staticmethod
    def setup_context(ctx, inputs: tuple[Tensor, Tensor, Tensor], output: Tensor) -> None:
        bias, x, weight = inputs
        ctx.save_for_backward(x, weight)
        ctx.bias_shape = bias.shape

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, Tensor | None, Tensor | None]:
        x, weight = ctx.saved_tensors
        need_bias, need_x, need_weight = ctx.needs_input_grad
        grad_bias = grad.sum_to_size(ctx.bias_shape) if need_bias else None
        grad_x = grad * weight.transpose(-1, -2) if need_x else None  # an outer product: no sum
        grad_w = torch.stack([a.t() @ g for a, g in zip(x, grad, strict=True)]) if need_weight else None
        return grad_bias, grad_x, grad_w


# ``Function.apply`` binds its arguments to ``inspect.signature(forward)`` on every call when a
# ``setup_context`` is defined (~20 us a call, 3 calls an update); a function's ``__signature__``
# is what ``inspect.signature`` returns without rebuilding it.
ScalarHeadLinear.forward.__signature__ = inspect.signature(ScalarHeadLinear.forward)


def layer_norm(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Layer norm over the last dimension with one affine pair per network (shapes as :func:`linear`)."""
    if weight.ndim == 4:
        weight, bias = weight.flatten(0, 1), bias.flatten(0, 1)
    return torch.addcmul(bias, torch.nn.functional.layer_norm(x, x.shape[-1:]), weight)


def run_layers(
    h: Tensor,
    weights: list[Tensor],
    biases: list[Tensor],
    norm_weights: list[Tensor],
    norm_biases: list[Tensor],
    activation: Callable[[Tensor], Tensor],
) -> Tensor:
    """An MLP's layers on ``h`` (``[networks, N, in]``), from its parameters alone: the function
    ``compile=true`` hands to ``torch.compile`` (tensors in, tensors out, nothing to guard on but
    shapes, dtypes and the activation)."""
    last = len(weights) - 1
    for i in range(last + 1):
        h = linear(h, weights[i], biases[i])
        if i < last:
            if norm_weights:
                h = layer_norm(h, norm_weights[i], norm_biases[i])
            h = activation(h)
    return h


class SeedBatchedLinear(nn.Module):
    """The parameters of ``y[k] = x[k] @ W[k] + b[k]`` for every seed ``k`` (``x``: ``[K, N, in]``),
    which :class:`SeedBatchedMLP` runs through :func:`linear`."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        bound = 1.0 / math.sqrt(in_features)
        weights, biases = [], []
        for g in generators:  # weight then bias from each seed's own generator
            weights.append((torch.rand(out_features, in_features, generator=g) * 2 - 1) * bound)
            biases.append((torch.rand(out_features, generator=g) * 2 - 1) * bound)
        # Stored as [K, in, out]: a layer is baddbmm(b, x, W) without a transpose.
        self.weight = nn.Parameter(torch.stack(weights).transpose(1, 2).contiguous().to(device))
        self.bias = nn.Parameter(torch.stack(biases).unsqueeze(1).to(device))

    def extra_repr(self) -> str:
        n_seeds = self.weight.shape[0]
        return f"n_seeds={n_seeds}, in_features={self.in_features}, out_features={self.out_features}"


class SeedBatchedLayerNorm(nn.Module):
    """The parameters of ``nn.LayerNorm`` over the last dimension with one affine pair per seed
    (``[K, 1, features]``, initialised as ``nn.LayerNorm``'s: weight 1, bias 0), which
    :class:`SeedBatchedMLP` runs through :func:`layer_norm`; ``x`` is ``[K, N, features]``."""

    def __init__(self, features: int, n_seeds: int, device: torch.device | str | None = None) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n_seeds, 1, features, device=device))
        self.bias = nn.Parameter(torch.zeros(n_seeds, 1, features, device=device))


ACTIVATION_FUNCTIONS: dict[type[nn.Module], Callable[[Tensor], Tensor]] = {
    nn.ReLU: torch.relu,
    nn.Tanh: torch.tanh,
    nn.LeakyReLU: torch.nn.functional.leaky_relu,  # nn.LeakyReLU's default slope, 0.01
}


class SeedBatchedMLP(nn.Module):
    """K independent MLPs ``in -> hidden... -> out``; several inputs are concatenated (as TorchRL's
    ``MLP`` does for ``Q(s, a)``). ``layer_norm``: a :class:`SeedBatchedLayerNorm` after every
    hidden linear layer, before its activation (the LayerNorm MLP of recent state-based agents)."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        hidden_sizes: Sequence[int],
        activation_class: type[nn.Module],
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        sizes = [in_features, *hidden_sizes, out_features]
        self.layers = nn.ModuleList(
            SeedBatchedLinear(i, o, generators, device) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.norms = nn.ModuleList(
            SeedBatchedLayerNorm(h, len(generators), device) for h in (hidden_sizes if layer_norm else ())
        )
        self.activation = activation_class()
        # A plain function, not the module: torch.compile guards on it, and one function is shared
        # by every MLP of the agent where each module instance would be a guard of its own.
        self.activation_fn = ACTIVATION_FUNCTIONS.get(activation_class, self.activation)
        self.in_features, self.out_features = in_features, out_features
        self.n_seeds = len(generators)
        self.layers_fn: Callable[..., Tensor] = run_layers  # compile_networks swaps in a compiled one

    def forward(self, *inputs: Tensor) -> Tensor:
        """``[K, ..., out]`` (or seed-major ``[K * M, out]``); ``[E, K, ..., out]`` for parameters
        lent with an ensemble dimension ``E`` in front, every member on the same input."""
        x = inputs[0] if len(inputs) == 1 else torch.cat(inputs, -1)
        lead = x.shape[:-1]
        h = x.reshape(self.n_seeds, -1, self.in_features)
        ensemble = self.layers[0].weight.shape[:-3]
        if ensemble:
            h = h.expand(*ensemble, *h.shape).flatten(0, 1)
            lead = (*ensemble, *lead)
        h = self.layers_fn(
            h,
            [layer.weight for layer in self.layers],
            [layer.bias for layer in self.layers],
            [norm.weight for norm in self.norms],
            [norm.bias for norm in self.norms],
            self.activation_fn,
        )
        return h.reshape(*lead, self.out_features).to(x.dtype)


def orthogonal_(mlp: SeedBatchedMLP, last_gain: float, generators: Sequence[torch.Generator]) -> nn.Module:
    """PPO's initialisation (Appendix C.2, the released code's ``layer_init``), seed by seed:
    orthogonal weights of gain ``sqrt(2)`` (``last_gain`` for the output layer) drawn from each
    seed's own generator, layer after layer, and zero biases. Returns ``mlp``, re-initialised."""
    last = len(mlp.layers) - 1
    with torch.no_grad():
        for i, layer in enumerate(mlp.layers):
            gain = last_gain if i == last else math.sqrt(2)
            for k, g in enumerate(generators):
                w = torch.empty(layer.out_features, layer.in_features)
                nn.init.orthogonal_(w, gain=gain, generator=g)
                layer.weight[k].copy_(w.T)
            layer.bias.zero_()
    return mlp


class SeedBatchedLogStd(nn.Module):
    """``loc -> (loc, scale)`` with a state-independent ``scale = exp(log_std)`` per seed and action
    dimension (``log_std`` is ``[K, action_dim]``), floored at 1e-4 as TorchRL's
    ``AddStateIndependentNormalScale``, which keeps one scale for the whole batch. ``loc`` is
    ``[K, ..., action_dim]`` or seed-major ``[K * M, action_dim]``."""

    def __init__(self, n_seeds: int, action_dim: int, init: float, device: torch.device | str | None = None):
        super().__init__()
        self.log_std = nn.Parameter(torch.full((n_seeds, action_dim), float(init), device=device))

    def forward(self, loc: Tensor) -> tuple[Tensor, Tensor]:
        k, a = self.log_std.shape
        scale = self.log_std.exp().clamp_min(1e-4).unsqueeze(1)
        return loc, scale.expand(k, loc.numel() // (k * a), a).reshape(loc.shape)


RECOMPILE_LIMIT = 64


def compile_networks(roots: Iterable[nn.Module], mode: str = "default") -> int:
    """Every :class:`SeedBatchedMLP` under the modules of ``roots`` (other values are skipped)
    runs its layers through one compiled :func:`run_layers`; returns how many MLPs were switched."""
    if mode not in MODES:
        raise ValueError(f"compile_mode must be one of {MODES}, got {mode!r}")
    config = compat.dynamo_config()
    config.recompile_limit = max(config.recompile_limit, RECOMPILE_LIMIT)
    compiled = torch.compile(run_layers, dynamic=False, mode=None if mode == "default" else mode)
    # TorchRL's losses keep their networks in the instance __dict__, outside the module registry.
    modules = [root for root in roots if isinstance(root, nn.Module)]
    tops = [top for root in modules for top in (root, *vars(root).values()) if isinstance(top, nn.Module)]
    mlps = {id(m): m for top in tops for m in top.modules() if isinstance(m, SeedBatchedMLP)}
    for mlp in mlps.values():
        mlp.layers_fn = compiled
    return len(mlps)


def compile_counts() -> dict[str, int]:
    """This process's ``torch.compile`` work so far, from ``torch._dynamo``'s own counters: graphs
    compiled, recompiles (compiles of :func:`run_layers` after its first: a new shape, grad mode
    or autocast state) and graph breaks (0 expected: the function is one graph)."""
    counters = compat.dynamo_counters()
    graphs = int(counters["stats"]["unique_graphs"])
    return {
        "graphs": graphs,
        "recompiles": max(0, int(counters["frames"]["ok"]) - 1),
        "graph_breaks": int(sum(counters["graph_break"].values())),
    }


ACTIVATIONS: dict[str, type[nn.Module]] = dict(zip(ACTIVATION_NAMES, (nn.ReLU, nn.Tanh), strict=True))


def activation_class(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {name!r}")
    return ACTIVATIONS[name]


def algo_mlp(
    algo: DictConfig,
    in_features: int,
    out_features: int,
    generators: Sequence[torch.Generator],
    device: torch.device | str | None = None,
) -> SeedBatchedMLP:
    """A :class:`SeedBatchedMLP` of ``algo.hidden_sizes``, ``algo.activation`` and ``algo.layer_norm``."""
    activation = activation_class(algo.activation)
    layer_norm = algo.get("layer_norm", False)
    return SeedBatchedMLP(
        in_features, out_features, algo.hidden_sizes, activation, generators, device, layer_norm
    )


def prepend(mask: TensorDictModuleBase | None, *modules: TensorDictModule) -> TensorDictSequential:
    """``TensorDictSequential(mask, *modules)``, or of ``modules`` alone without a mask."""
    return TensorDictSequential(*([mask] if mask is not None else []), *modules)


def make_gaussian_actor(
    obs_dim: int,
    action_spec: TensorSpec,
    algo: DictConfig,
    in_key: str,
    mask: TensorDictModuleBase | None,
    generators: Sequence[torch.Generator],
    device: str = "cpu",
) -> ProbabilisticActor:
    """SAC's tanh-Gaussian policy (:func:`algo_mlp`): ``MLP -> (loc, scale)`` on ``in_key``; its
    sample is ``tanh(loc + scale * noise)`` scaled to the bounds, with ``noise`` read from the
    tensordict (see :class:`SeedTanhNormal`)."""
    net = algo_mlp(algo, obs_dim, 2 * action_spec.shape[-1], generators, device)
    low, high = action_spec.space.low.to(device), action_spec.space.high.to(device)
    if not bool((high > low).all()):
        raise ValueError(f"the action bounds must have high > low, got low={low}, high={high}")
    params = TensorDictModule(
        nn.Sequential(net, NormalParamExtractor()), in_keys=[in_key], out_keys=["loc", "scale"]
    )
    return ProbabilisticActor(
        prepend(mask, params),
        in_keys=["loc", "scale", NOISE_KEY],
        spec=action_spec,
        distribution_class=SeedTanhNormal,
        distribution_kwargs={
            "low": low,
            "high": high,
            "unit_bounds": bool((low == -1).all() and (high == 1).all()),  # checked once, here
        },
        return_log_prob=False,
        default_interaction_type="random",
    )


def deterministic_tanh_actor(actor: ProbabilisticActor, action_spec: TensorSpec) -> TensorDictSequential:
    """The deterministic policy of a tanh-Gaussian ``actor``, ``tanh(loc)`` scaled to the bounds
    (what its distribution's deterministic sample is), without building a distribution at every
    step: the evaluation policy. Shares ``actor``'s modules, hence its live parameters and mask."""
    return TensorDictSequential(
        actor[0], TanhModule(in_keys=["loc"], out_keys=["action"], spec=action_spec, clamp=True)
    )


def make_q_networks(
    obs_dim: int,
    action_dim: int,
    algo: DictConfig,
    in_key: str,
    mask: TensorDictModuleBase | None,
    generators: Sequence[torch.Generator],
    device: str = "cpu",
) -> list[TensorDictSequential]:
    """``algo.num_q_nets`` independently initialised ``Q(s, a)`` nets (twin critics), each behind
    the mask, with ``algo.hidden_sizes``, ``algo.activation`` and ``algo.layer_norm``.

    Passing a list to ``SACLoss``/``TD3Loss`` keeps each net's own initialisation (a single net
    would be copied and its copies re-sampled by TorchRL from the global generator).
    """
    nets = []
    for _ in range(algo.num_q_nets):
        mlp = algo_mlp(algo, obs_dim + action_dim, 1, generators, device)
        q = TensorDictModule(mlp, in_keys=[in_key, "action"], out_keys=["state_action_value"])
        nets.append(prepend(mask, q))
    return nets


ACTION_KEY = "action"
NOISE_KEY = "noise"


class SeedNoise:
    """One generator per seed; every draw has the seed dimension first (``shape[0] == K``)."""

    def __init__(self, generators: Sequence[torch.Generator]) -> None:
        self.generators = list(generators)

    @property
    def n_seeds(self) -> int:
        return len(self.generators)

    def _draw(self, fn, shape: Sequence[int], dtype: torch.dtype, device: torch.device) -> Tensor:
        if shape[0] != self.n_seeds:
            raise ValueError(
                f"a draw for {self.n_seeds} seeds needs a leading dim of {self.n_seeds}, got {shape}"
            )
        gen_device = self.generators[0].device
        slices = [fn(tuple(shape[1:]), generator=g, dtype=dtype, device=gen_device) for g in self.generators]
        return torch.stack(slices).to(device, non_blocking=True)

    def normal(self, shape: Sequence[int], dtype: torch.dtype, device: torch.device) -> Tensor:
        return self._draw(torch.randn, shape, dtype, device)

    def uniform(self, shape: Sequence[int], dtype: torch.dtype, device: torch.device) -> Tensor:
        return self._draw(torch.rand, shape, dtype, device)

    def state_dict(self) -> list[Tensor]:
        return [g.get_state() for g in self.generators]

    def load_state_dict(self, states: Sequence[Tensor]) -> None:
        for g, s in zip(self.generators, states, strict=True):
            g.set_state(s)


class _NoGradSample:
    """``sample`` is ``rsample`` without its graph (the distributions below reparameterise)."""

    def sample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)


class _GivenNoiseNormal(_NoGradSample, D.Normal):
    """``loc + scale * eps`` with a given ``eps`` (rsample and sample)."""

    def __init__(self, loc: Tensor, scale: Tensor, eps: Tensor) -> None:
        super().__init__(loc, scale, validate_args=False)
        self.eps = eps

    def rsample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        if len(sample_shape):
            raise ValueError("a given-noise sample is one sample per element (no sample_shape)")
        return self.loc + self.eps.to(self.loc.dtype) * self.scale


class SeedTanhNormal(TanhNormal):
    """TorchRL's ``TanhNormal`` (bounds, safe tanh, log-prob correction unchanged) whose Gaussian
    sample is ``loc + scale * noise`` with ``noise`` read from the tensordict (the actor's
    ``noise`` in-key), drawn per seed by the agent."""

    def __init__(
        self, loc: Tensor, scale: Tensor, noise: Tensor, low: Tensor, high: Tensor, unit_bounds: bool = False
    ) -> None:
        self.noise = noise
        if unit_bounds:  # every DMC task's: built without TorchRL's per-call reads of the bounds
            compat.tanh_normal_unit_bounds(self, loc, scale, low, high)
        else:
            super().__init__(loc, scale, low=low, high=high)

    def update(self, loc: Tensor, scale: Tensor) -> None:
        super().update(loc, scale)
        if not isinstance(self.root_dist, _GivenNoiseNormal):
            normal = _GivenNoiseNormal(self.loc, self.scale, self.noise)
            self.base_dist = D.Independent(normal, self._event_dims) if self._event_dims > 0 else normal


class SeedNormal(_NoGradSample, IndependentNormal):
    """TorchRL's ``IndependentNormal`` (PPO's policy) whose samples draw each seed's Gaussian noise
    from its own stream (``noise``, passed through ``distribution_kwargs``): ``loc`` is
    ``[K, ..., action_dim]`` or seed-major ``[K * M, action_dim]``. Log-probabilities and entropy
    are TorchRL's; the loss never samples."""

    def __init__(self, loc: Tensor, scale: Tensor, noise: SeedNoise, **kwargs) -> None:
        self.noise = noise
        super().__init__(loc, scale, **kwargs)

    def rsample(self, sample_shape: Sequence[int] = ()) -> Tensor:
        if len(sample_shape):
            raise ValueError("a per-seed sample is one sample per element (no sample_shape)")
        loc, scale = self.base_dist.loc, self.base_dist.scale
        k = self.noise.n_seeds
        eps = self.noise.normal((k, loc.numel() // k), loc.dtype, loc.device).reshape(loc.shape)
        return loc + eps * scale


class NoiseInput(TensorDictModuleBase):
    """Writes the ``noise`` entry SAC's actor reparameterises with: a per-seed standard normal
    draw of shape ``[*batch, action_dim]`` when acting, zeros under
    ``ExplorationType.DETERMINISTIC`` (evaluation draws nothing, so it never shifts the
    exploration stream)."""

    def __init__(self, action_dim: int, noise: SeedNoise) -> None:
        super().__init__()
        self.in_keys = []
        self.out_keys = [NOISE_KEY]
        self.action_dim = action_dim
        self.noise = noise

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = (*tensordict.batch_size, self.action_dim)
        device = tensordict.device or torch.device("cpu")
        if exploration_type() == ExplorationType.DETERMINISTIC:
            eps = torch.zeros(shape, device=device)
        else:
            eps = self.noise.normal(shape, torch.float32, device)
        tensordict.set(NOISE_KEY, eps)
        return tensordict


class GaussianActionNoise(TensorDictModuleBase):
    """TD3's exploration: ``clip(a + N(0, sigma^2), low, high)`` with per-seed noise; the bare
    action under ``ExplorationType.DETERMINISTIC`` (evaluation), as TorchRL's
    ``AdditiveGaussianModule``."""

    def __init__(self, sigma: float, low: Tensor, high: Tensor, noise: SeedNoise) -> None:
        super().__init__()
        self.in_keys = [ACTION_KEY]
        self.out_keys = [ACTION_KEY]
        self.sigma = float(sigma)
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.noise = noise

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() in (ExplorationType.RANDOM, None):
            action = tensordict.get(ACTION_KEY)
            eps = self.noise.normal(action.shape, action.dtype, action.device)
            tensordict.set(ACTION_KEY, torch.clamp(action + self.sigma * eps, self.low, self.high))
        return tensordict


class WarmupPolicy(TensorDictModuleBase):
    """The acting policy of an off-policy run: uniform random actions while ``warmup`` is set (the
    first ``learning_starts`` frames, Appendix C), then ``policy``.

    Only ``action`` is written to the collected data, so the replay buffer does not store the
    policy's intermediate entries (masked inputs, ``loc``, ``scale``). Outside
    ``ExplorationType.RANDOM`` (the collector's construction call) a warm-up action is the middle
    of the action box and draws nothing, so building a collector again on resume leaves the
    exploration streams where the checkpoint left them.
    """

    def __init__(self, policy: TensorDictModuleBase, low: Tensor, high: Tensor, noise: SeedNoise) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys = list(policy.in_keys)
        self.out_keys = [ACTION_KEY]
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.noise = noise
        self.warmup = True

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.warmup:
            shape = (*tensordict.batch_size, self.low.shape[-1])
            if exploration_type() in (ExplorationType.RANDOM, None):
                u = self.noise.uniform(shape, self.low.dtype, self.low.device)
            else:
                u = torch.full(shape, 0.5, dtype=self.low.dtype, device=self.low.device)
            action = self.low + (self.high - self.low) * u
        else:
            action = self.policy(tensordict.select(*self.in_keys)).get(ACTION_KEY)
        tensordict.set(ACTION_KEY, action)
        return tensordict


class SmoothingNoise(TensorDictModuleBase):
    """TD3's target-policy smoothing, ``a + clip(sigma * eps, -c, c)``, with ``eps`` drawn per
    seed (:meth:`drawn`) for one target computation; the identity outside it (acting, evaluation,
    the actor loss). The last module of TD3's actor, so it acts on the target actor's action
    inside ``TD3Loss.value_loss``, which then clamps to the bounds as it would its own noise."""

    def __init__(self, sigma: float, clip: float, noise: SeedNoise) -> None:
        super().__init__()
        self.in_keys = [ACTION_KEY]
        self.out_keys = [ACTION_KEY]
        self.sigma, self.clip = float(sigma), float(clip)
        self.noise = noise
        self.eps: Tensor | None = None

    def drawn(self, shape: Sequence[int], device: torch.device) -> AbstractContextManager[None]:
        """Inside, the actor adds one fresh per-seed draw of ``shape`` (``[K, B, action_dim]``)."""
        if self.sigma == 0:  # TD3 without smoothing draws nothing
            return nullcontext()
        eps = self.noise.normal(shape, torch.float32, device)
        return setting(self, "eps", (eps * self.sigma).clamp(-self.clip, self.clip))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.eps is not None:
            action = tensordict.get(ACTION_KEY)
            tensordict.set(ACTION_KEY, action + self.eps.to(action.dtype))
        return tensordict
