"""What every agent is and is made of: the agent contract (:class:`Agent`) and the per-seed
pieces SAC, TD3 and PPO share (optimizers and per-seed clipping, divergence, seed slices of the
state, precision, the Q ensemble's batched call, the off-policy builder).

The agent contract. The loops and the run lifecycle read an agent through :class:`Agent` only:
``policy`` (acts in the training env), ``actor`` (the deterministic policy that is evaluated),
``n_seeds``, ``update(batch)``, ``method``, ``noise`` (each seed's exploration stream, saved with
the checkpoint), ``health`` (:class:`SeedHealth`), ``freeze(k, info)``, ``state_dict()``,
``seed_state_dict(k)``, ``load_seed_state_dicts(states)``; an on-policy agent also
``advantage`` and ``minibatches`` (:mod:`absmask_rl.loops.training`). ``HOOKS`` names the method
hooks its update calls (:func:`~absmask_rl.methods.base.refuse_unheard`).

Precision. Mixed precision for the networks of an update (``precision`` config key).

``bf16`` runs the updates' forward passes under ``torch.autocast`` with bfloat16: matrix products
and activations in bf16 (CPUs with AMX or AVX512-BF16 and recent GPUs run them several times faster), float32
master weights, optimizer states, losses and distributions (the seed-batched MLPs return float32).
``fp32`` (the default) changes nothing. Acting and evaluation always run in float32.

Why :meth:`Precision.autocast` takes the loss and the parameter sets a block reads: autocast
caches a cast only for a leaf that requires grad, so the functional, target and detached weights
TorchRL's losses lend their networks were re-cast in every forward, and under TorchRL's ``vmap``
of the Q ensemble (replaced since by one batched call, :mod:`absmask_rl.algos.agent`)
autocast saw ``baddbmm`` split into a bf16 product and a float32 bias add, so activations were
cast again at every layer. So the block casts every seed-batched layer's weight and bias once,
differentiably (the gradient reaches the float32 master weight through the cast, as through
autocast's own), and lends the copies to the loss for its duration: every network then runs
autocast's plain ``baddbmm`` (products, bias adds, activations in bf16), and one SAC
``batch_seeds=8`` update took ~24 % less time on a CPU core (docs "Benchmarks"). One cast per
block, not per update: TD3 steps the critic between its two losses, so each block casts what it
reads.

Divergence. A seed of a batch that diverges stops alone: its agent is frozen, the other seeds train on.

Why masked updates: a non-finite loss or gradient in seed ``k`` must not end the batch (K - 1
healthy runs lost, and the divergence rate, itself a result, unmeasurable), and finding out which
seed went bad needs a host sync, which the hot loop must not make per update. So every update
computes, on the device, ``ok = alive & finite(seed's losses) & finite(seed's gradient norm)``,
zeroes the gradients of every seed that is not ``ok``, and the Adam first moments of what its
policy reads (actor and masks, :attr:`SeedHealth.policy_params`), so its step changes none of
them (the other seeds' slices are untouched: no parameter is shared between seeds, see
:mod:`absmask_rl.algos.sac`), and folds ``ok`` into ``alive``; for a lone seed it skips the
optimizers' steps instead (fused Adam's ``found_inf``). :meth:`SeedHealth.hold` notes on the
device the update a seed stopped at. The training monitor reads that at its log rows and
evaluations (:meth:`SeedHealth.newly_diverged`, one host read each) and freezes a newly diverged
seed: a copy of its slice of every parameter, target network and optimizer moment, written back
after every later update, so its whole state stops changing (Adam's step count is shared by the
seeds and keeps counting). Between the update that stopped it and that read, its policy stays
that of its last finite update; what its policy never reads may move (its critic coasting on Adam's
moments, whose zeroing would cost another pass over the largest gradients per update, its target
networks, Adam's second moments). (A lone seed that diverges ends its run at that read; its last
checkpoint is the last evaluation's.)

A diverged seed still acts and is evaluated in lockstep with the others (with its frozen, finite
policy), so its records run to the end of the job. Hand-written: neither TorchRL nor PyTorch
skips an optimizer step per slice of a parameter (``GradScaler``'s ``found_inf`` skips all of it).

Optimizers. The optimizers of an actor-critic agent and its masks (one rule for SAC and TD3), and gradient
clipping per seed.

Which optimizer steps a mask: a mask trained by one loss joins that loss's network optimizer; a
mask trained by both (``mask=shared``) gets an optimizer of its own, ``"mask"``, which the agent
steps once per update, on the sum of the gradients the update's losses gave it. That is the
paper's Eq. 2, ``phi <- phi - eta_phi grad_phi L``, with ``L`` the sum of the losses that train
the mask: one step, one learning rate ``eta_phi`` (``mask.lr``; null: the critic's), one set of
Adam moments, whatever the algorithm's schedule of losses (TD3's delayed actor loss adds its
gradient on the updates that compute it).

Seed slices. One seed's slice of a seed-batched agent's state: what each seed's ``checkpoint.pt`` holds.

A batched agent's tensors carry the seed dimension: dim 0 for the actor, the masks, SAC's
``log_alpha``, PPO's critic and log-stds, and their optimizer states; dim 1 for the Q nets, which
TorchRL's losses stack in front (``[num_q, K, ...]``). Everything else (action bounds,
``alpha_init``, Adam's step count) is shared by the seeds and copied as is. A seed's slice keeps
its seed dimension with size 1, so it is exactly the state of the same agent run alone
(``batch_seeds=1``) and slices concatenate back along the same dimensions.

The Q ensemble. The Q ensemble of TorchRL's ``SACLoss``/``TD3Loss`` as one batched call instead of ``vmap``.

TorchRL stacks the parameters of its ``num_qvalue_nets`` critics into one tensordict
(``qvalue_network_params``, leaves ``[num_q, K, in, out]`` for our seed-batched MLPs) and
evaluates them through one function per loss, built in ``LossModule._make_vmap``:
``SACLoss._vmap_qnetworkN0`` (one input for every Q net) and ``TD3Loss._vmap_qvalue_network00``
(one input per Q net, which TD3 always makes by expanding a single one). Both are
``torch.vmap`` over the Q-net dimension, whose batching rule for ``baddbmm`` runs the product
and the bias add as separate ops (one more elementwise pass per layer, forward and backward) and
which adds its own per-op dispatch; the elementwise tail and the bookkeeping of a
``batch_seeds=8`` SAC update took more time than its products (docs "Benchmarks").

:func:`ensemble_call` replaces those functions: the critic parameters go into the module as
they are (``[num_q, K, in, out]``), and :class:`~absmask_rl.modules.networks.SeedBatchedMLP`
reads a leading Q-net dimension as more independent networks (``[num_q * K]``: one ``baddbmm``
with its bias per layer, one activation call). The mask in front of the critic is applied once,
as under ``vmap`` (its input is not batched over the Q nets). The result is a tensordict without
batch dimensions holding the ``[num_q, K, B, 1]`` values: TorchRL's losses only ``get`` them.
"""

from __future__ import annotations

import contextlib
import functools
import timeit
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn
from torch.nn.utils import clip_grad_norm_, get_total_norm
from torch.optim import Adam, Optimizer
from torchrl.envs import EnvBase
from torchrl.objectives import SoftUpdate, ValueEstimators

from absmask_rl import compat
from absmask_rl.methods.base import AgentParts, Method, refuse_unheard
from absmask_rl.modules.networks import SeedBatchedLinear, make_q_networks
from absmask_rl.modules.options import PRECISIONS
from absmask_rl.modules.routing import LOSSES

FAST_BF16 = 0.5  # a bf16 product at most half fp32's time: fast bf16 units (measured 0.15-0.26)


def fast_bf16(device: str) -> bool:
    """Whether ``device`` has fast bf16 matrix units: a CUDA GPU of compute capability 8.0 or later
    (Ampere: bf16 tensor cores), a CPU with AMX tiles, or a CPU whose bf16 ``[1, 256, 256]``
    product runs in at most half fp32's time, measured now (:func:`bf16_slowdown`). Measured
    because torch names no CPU's bf16 units: an AMD EPYC with AVX512-BF16 ran bf16 products in
    0.26x fp32's time and a ``batch_seeds=8`` SAC update 2.7x faster end to end (docs
    "Benchmarks"), while an AVX2-only CPU emulates them (a ``[8, 256, 256]`` product ~90x slower
    than fp32, an update ~12x); the margin to the threshold is 2x either way."""
    if str(device).startswith("cuda"):
        return torch.cuda.get_device_capability(torch.device(device)) >= (8, 0)
    return compat.amx_tile_supported() or bf16_slowdown(256) <= FAST_BF16


def resolve_precision(name: str, device: str) -> str:
    """``auto``: ``bf16`` where the device has fast bf16 matrix units (:func:`fast_bf16`), else
    ``fp32``; other names as they are. Resolved before a run starts, so its ``config.yaml`` says
    which precision it trained in."""
    if name != "auto":
        return name
    return "bf16" if fast_bf16(device) else "fp32"


def bf16_slowdown(size: int = 128, repeats: int = 3) -> float:
    """How many times slower a bf16 ``[1, size, size]`` product runs than fp32's on this CPU, one
    thread, now (the best of ``repeats``; ~0.1 s where bf16 is emulated)."""

    def best(dtype: torch.dtype) -> float:
        a = torch.randn(1, size, size).to(dtype)
        torch.bmm(a, a)  # warm-up
        return min(timeit.repeat(lambda: torch.bmm(a, a), number=1, repeat=repeats))

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return best(torch.bfloat16) / best(torch.float32)
    finally:
        torch.set_num_threads(threads)


def slow_bf16_warning(name: str, device: str) -> str | None:
    """The one warning a run prints at start when it was asked for ``precision=bf16`` on a device
    without fast bf16 matrix units (:func:`fast_bf16`), with the measured (CPU) or known (GPU)
    reason and the advice; ``None`` otherwise."""
    if name != "bf16" or fast_bf16(device):
        return None
    advice = (
        "precision=auto picks fp32 here (bf16 is for CPUs with AMX or fast bf16 products, GPUs of "
        "compute capability >= 8.0)"
    )
    if str(device).startswith("cuda"):
        major, minor = torch.cuda.get_device_capability(torch.device(device))
        return (
            f"precision=bf16 on {device} (compute capability {major}.{minor} < 8.0, no bf16 tensor "
            f"cores): bf16 products are not faster than fp32 there; {advice}"
        )
    capability = torch.backends.cpu.get_cpu_capability()
    return (
        f"precision=bf16 on a CPU without fast bf16 products (torch CPU capability {capability}): a "
        f"bf16 matrix product took {bf16_slowdown():.1f}x the time of fp32 just now (a batch_seeds=8 "
        f"SAC update measured ~12x slower on an AVX2 CPU); {advice}"
    )


@dataclass(frozen=True)
class Precision:
    name: str = "fp32"
    device_type: str = "cpu"

    def __post_init__(self) -> None:
        if self.name not in PRECISIONS[:2]:
            allowed = PRECISIONS[:2]  # "auto" is resolved to one of them first
            raise ValueError(f"precision must be one of {allowed}, got {self.name!r}")

    @contextlib.contextmanager
    def autocast(self, loss: nn.Module | None = None, params: tuple[str, ...] = ()) -> Iterator[None]:
        """Autocast for a block of ``loss``'s calls; ``params`` names the loss's parameter sets the
        block reads (``"qvalue_network_params"``, ``"target_actor_network_params"``, ...). A name
        left out is still correct, only cast in every forward again.

        Inside, ``loss.<name>`` reads a bf16 copy of each named parameter set's seed-batched layer
        weights and biases (the operands of its products). The copy goes in the loss's instance
        ``__dict__``, which attribute lookup reads before ``nn.Module``'s registry; TorchRL's cached
        derived sets (the detached critic) are erased on the way in and out so that they derive from
        the copy inside and the master outside."""
        if self.name == "fp32":
            yield
            return
        lent = {}
        with torch.autocast(self.device_type, dtype=torch.bfloat16):
            for name in params if loss is not None else ():
                network = getattr(loss, name.removeprefix("target_").removesuffix("_params"))
                keys = {
                    (*path.split("."), leaf)
                    for path, module in network.named_modules()
                    if isinstance(module, SeedBatchedLinear)
                    for leaf in ("weight", "bias")
                }
                master = getattr(loss, name)
                cast = {k: v.to(torch.bfloat16) if k in keys else v for k, v in master.items(True, True)}
                lent[name] = TensorDict(cast, batch_size=master.batch_size)
            if lent:
                compat.erase_loss_cache(loss)
                loss.__dict__.update(lent)
            try:
                yield
            finally:
                for name in lent:
                    del loss.__dict__[name]
                if lent:
                    compat.erase_loss_cache(loss)


class SeedHealth:
    """Which seeds of a batch still train. ``alive`` (``[K]`` bool, on the agent's device) is
    updated inside every update; :attr:`diverged` (seed index -> ``{"frame", "losses"}``) on the
    host, when the monitor finds a seed newly diverged."""

    def __init__(self, n_seeds: int, device: torch.device | str) -> None:
        self.alive = torch.ones(n_seeds, dtype=torch.bool, device=device)
        self.updates = torch.zeros((), dtype=torch.long, device=device)  # updates held in this process
        self.stopped_at = torch.full((n_seeds,), -1, dtype=torch.long, device=device)  # -1: training
        self.stopped_now = torch.zeros(n_seeds, dtype=torch.bool, device=device)  # in the last update
        self.policy_params: set[int] = set()  # ids of the tensors the policy reads (the agent sets them)
        self.diverged: dict[int, dict] = {}
        self._frozen: list[tuple[Tensor, Tensor]] = []  # (a frozen seed's live slice, its copy)

    @property
    def n_seeds(self) -> int:
        return self.alive.shape[0]

    def guard(
        self, losses: Tensor, norms: Sequence[Tensor], optimizers: Sequence[tuple[Optimizer, Sequence[int]]]
    ) -> None:
        """After the backward, before the steps: ``losses`` ``[K]`` (every loss term of each
        seed, summed), ``norms`` ``[K]`` gradient norms (one per optimizer), ``optimizers`` the
        optimizers about to step, each with its parameters' seed dimensions. A seed that is not
        ``ok`` is not stepped: its gradients are zeroed; a lone seed's step is skipped whole, on
        the device, through the fused Adam's ``found_inf`` (as ``GradScaler`` skips a step)."""
        ok = self.alive & torch.isfinite(losses)
        for n in norms:
            ok = ok & torch.isfinite(n)
        self.alive.copy_(ok)
        bad = ~ok
        if self.n_seeds == 1:
            found_inf = bad.to(torch.float32).reshape(())
            for opt, _ in optimizers:
                compat.set_found_inf(opt, found_inf)
            return
        view = functools.cache(lambda ndim, d: bad.view([-1 if i == d else 1 for i in range(ndim)]))
        for opt, dims in optimizers:
            params = [p for g in opt.param_groups for p in g["params"]]
            for p, d in zip(params, dims, strict=True):
                if p.grad is not None:
                    p.grad.masked_fill_(view(p.grad.ndim, d), 0.0)
                    if id(p) in self.policy_params:  # its momentum too: the policy takes no step
                        momentum = opt.state.get(p, {}).get("exp_avg")
                        if momentum is not None:
                            momentum.masked_fill_(view(momentum.ndim, d), 0.0)

    def hold(self) -> None:
        """After every step of an update, on the device: the update a seed stopped at is noted
        (:attr:`stopped_at`, :attr:`stopped_now`), and the frozen seeds' state goes back as it was
        frozen."""
        self.stopped_now = ~self.alive & (self.stopped_at < 0)
        torch.where(self.stopped_now, self.updates, self.stopped_at, out=self.stopped_at)
        self.updates.add_(1)
        for target, frozen in self._frozen:
            target.copy_(frozen)

    def newly_diverged(self) -> list[tuple[int, int]]:
        """The seeds that stopped since the last call, each with the update it stopped at (counted
        from 0 in this process, as :meth:`hold` counts): one host read."""
        stopped = self.stopped_at.tolist()
        return [(k, u) for k, u in enumerate(stopped) if u >= 0 and k not in self.diverged]

    def freeze(self, k: int, views: Sequence[Tensor], info: dict) -> None:
        """Seed ``k`` diverged (``info``: where and how); ``views``: its slices of every state
        tensor that changes, kept as they are now from here on."""
        self.diverged[k] = info
        self.alive[k] = False
        self._frozen += [(v, v.detach().clone()) for v in views]

    def all_diverged(self) -> bool:
        return len(self.diverged) == self.n_seeds

    def seed_state(self, k: int) -> dict | None:
        """What seed ``k``'s checkpoint keeps: its divergence, ``None`` while it trains."""
        return self.diverged.get(k)


MASK_OPTIMIZER = "mask"


def adam(params: list[Tensor] | list[dict], lr: float | None = None) -> Adam:
    """Adam with PyTorch's fused kernel (one kernel per step on CPU and CUDA; measured 7-8 % faster
    per SAC update than ``foreach`` here)."""
    return Adam(params, fused=True) if lr is None else Adam(params, lr=lr, fused=True)


def adam_with_masks(
    params: list[Tensor], lr: float, mask_params: list[Tensor], mask_lr: float | None
) -> Adam:
    """``mask_lr=None`` (the paper's setting): the masks join the network's param group; otherwise
    they get a group of their own (measured: an extra single-tensor group costs more than the
    mask's forward)."""
    if mask_lr is None or mask_lr == lr:
        return adam([{"params": params + mask_params, "lr": lr}])
    return adam([{"params": params, "lr": lr}, {"params": mask_params, "lr": mask_lr}])


def trainable(params: TensorDictBase) -> list[Tensor]:
    """The leaves of a loss module's parameter tensordict that take gradients (not its buffers)."""
    return [p for p in params.values(True, True) if p.requires_grad]


def clip_grad_norm_per_seed(
    params: Sequence[Tensor], seed_dims: Sequence[int], max_norm: float | None = None
) -> Tensor:
    """``torch.nn.utils.clip_grad_norm_`` applied to each seed of a seed batch on its own
    (``max_norm=None``: the norms only, nothing clipped).

    Seed ``k``'s norm is taken over its slices of every gradient (``seed_dims[i]`` is the seed
    dimension of ``params[i]``) and only its slices are scaled, so one seed's large gradient never
    shrinks another's. Same formula as PyTorch: scale by ``min(1, max_norm / (norm + 1e-6))``.
    Hand-written: PyTorch clips one global norm. Returns the per-seed norms before clipping
    (``[K]``; no gradient: 0).
    """
    grads = [(p.grad, d) for p, d in zip(params, seed_dims, strict=True) if p.grad is not None]
    if not grads:
        return torch.zeros(1, device=params[0].device if params else "cpu")
    if all(g.shape[d] == 1 for g, d in grads):  # one seed: PyTorch's own (fused) kernels
        if max_norm is None:
            return get_total_norm([g for g, _ in grads]).view(1)
        return clip_grad_norm_([p for p in params if p.grad is not None], max_norm, foreach=True).reshape(1)
    if max_norm is None:  # the norms only say which seeds are finite: the faster reduction
        norms = torch.stack([_seed_norm(g, d) for g, d in grads])
        return torch.linalg.vector_norm(norms, dim=0)
    norms = torch.stack(
        [torch.linalg.vector_norm(g, dim=[i for i in range(g.ndim) if i != d]) for g, d in grads]
    )
    total = torch.linalg.vector_norm(norms, dim=0)
    coef = torch.clamp(max_norm / (total + 1e-6), max=1.0)
    for g, d in grads:
        g.mul_(coef.view([-1 if i == d else 1 for i in range(g.ndim)]))
    return total


def _seed_norm(grad: Tensor, seed_dim: int) -> Tensor:
    """Each seed's norm of ``grad`` (``[K]``), reduced over the contiguous dimensions behind the seed
    dimension first: a Q net's gradient (``[num_q, K, in, out]``, seed dimension 1) took ~6x longer
    reduced over dimensions 0, 2 and 3 at once (docs "Benchmarks"). It rounds differently from the
    one-pass norm, so it serves only where the norm is not used to scale (nothing is clipped)."""
    inner = list(range(seed_dim + 1, grad.ndim))
    norms = torch.linalg.vector_norm(grad, dim=inner) if inner else grad.abs()
    return torch.linalg.vector_norm(norms, dim=list(range(seed_dim))) if seed_dim else norms


def actor_critic_optimizers(
    networks: dict[str, tuple[list[Tensor], int, float]], method: Method
) -> tuple[dict[str, Adam], dict[str, list[int]], dict[str, list[Tensor]]]:
    """``networks``: loss name (``"critic"``, ``"actor"``) -> (its network's trainable tensors,
    their seed dimension, learning rate). Returns the optimizers (one per network, plus
    ``"mask"`` for a mask both losses train), each optimizer's seed dimensions in its parameter
    order, and each loss's backward inputs (its network's tensors and every mask it trains). The
    masks are the method's :meth:`~absmask_rl.methods.base.Method.param_groups`."""
    groups = method.param_groups()
    trained_masks = {name: [p for g in groups.get(name, []) for p in g["params"]] for name in networks}
    mask_lr = next((g["lr"] for name in LOSSES for g in groups.get(name, []) if "lr" in g), None)
    shared = [p for p in trained_masks["critic"] if any(p is q for q in trained_masks["actor"])]
    optimizers, seed_dims, trained = {}, {}, {}
    for name, (params, seed_dim, lr) in networks.items():
        own = [p for p in trained_masks[name] if all(p is not q for q in shared)]
        optimizers[name] = adam_with_masks(params, lr, own, mask_lr)
        seed_dims[name] = [seed_dim] * len(params) + [0] * len(own)
        trained[name] = params + trained_masks[name]
    if shared:
        optimizers[MASK_OPTIMIZER] = adam(shared, mask_lr if mask_lr is not None else networks["critic"][2])
        seed_dims[MASK_OPTIMIZER] = [0] * len(shared)
    return optimizers, seed_dims, trained


def step_optimizers(
    health: SeedHealth,
    losses: Tensor,
    steps: Sequence[tuple[Optimizer, Sequence[int], bool]],
    max_grad_norm: float | None,
) -> None:
    """Clip per seed, guard, step: ``steps`` are ``(optimizer, its parameters' seed dimensions,
    whether ``max_grad_norm`` clips it)``; each seed's gradient norm (clipped ones' before
    clipping) and ``losses`` (``[K]``) decide which seeds step (:meth:`SeedHealth.guard`)."""
    norms = []
    for optimizer, dims, clipped in steps:
        params = [p for g in optimizer.param_groups for p in g["params"]]
        norms.append(clip_grad_norm_per_seed(params, dims, max_grad_norm if clipped else None))
    health.guard(losses, norms, [(optimizer, dims) for optimizer, dims, _ in steps])
    for optimizer, _, _ in steps:
        optimizer.step()


class IncompatibleStateError(ValueError):
    """A seed state that this version of an agent cannot load (for example one written before its
    networks changed shape). The run lifecycle reports it as a bad checkpoint, naming the file."""


# Seed-batched leaves of a loss state dict: the weights of every SeedBatchedMLP
# (``...layers.<i>.weight`` / ``.bias``, its LayerNorms' ``...norms.<i>.*``), Q-net ones stacked
# behind TorchRL's num_q dimension, and SAC's per-seed log_alpha.
Q_PREFIXES = ("qvalue_network_params.", "target_qvalue_network_params.")


def take_seed(tensor: Tensor, dim: int | None, k: int) -> Tensor:
    """Seed ``k``'s slice along ``dim`` (kept, size 1), or a copy of a shared tensor (``dim=None``)."""
    return tensor.detach().clone() if dim is None else tensor.detach().narrow(dim, k, 1).clone()


def loss_seed_dim(key: str) -> int | None:
    """The seed dimension of a TorchRL loss state-dict entry, ``None`` if shared by the seeds."""
    if key == "log_alpha" or key.endswith(".log_std"):  # SAC's entropy coefficients, PPO's log-stds
        return 0
    parts = key.split(".")
    if len(parts) < 3 or parts[-3] not in ("layers", "norms") or parts[-1] not in ("weight", "bias"):
        return None
    return 1 if key.startswith(Q_PREFIXES) else 0


def optimizer_state(optimizer: Optimizer, seed_dims: Sequence[int], k: int) -> dict:
    """Seed ``k``'s slice of an optimizer's ``state_dict`` (``seed_dims`` in param-group order)."""
    state = optimizer.state_dict()
    sliced = {
        i: {
            name: take_seed(v, seed_dims[i] if v.ndim > 0 else None, k) if isinstance(v, Tensor) else v
            for name, v in s.items()
        }
        for i, s in state["state"].items()
    }
    return {**state, "state": sliced}


def join_loss_states(states: Sequence[Mapping[str, Tensor]]) -> dict[str, Tensor]:
    """The batch's loss state from its seeds' slices (the inverse of :meth:`Agent.seed_state_dict`'s)."""
    out = {}
    for key, first in states[0].items():
        dim = loss_seed_dim(key)
        out[key] = first if dim is None else torch.cat([s[key] for s in states], dim)
    return out


def join_optimizer_states(states: Sequence[dict], seed_dims: Sequence[int]) -> dict:
    """An optimizer's ``state_dict`` from its seeds' slices (the inverse of :func:`optimizer_state`)."""
    joined = {
        i: {
            name: torch.cat([s["state"][i][name] for s in states], seed_dims[i])
            if isinstance(v, Tensor) and v.ndim > 0
            else v
            for name, v in first.items()
        }
        for i, first in states[0]["state"].items()
    }
    return {**states[0], "state": joined}


EnsembleFn = Callable[[TensorDictBase, TensorDictBase], TensorDictBase]


def ensemble_call(network: TensorDictModuleBase, expanded_input: bool, vmapped: EnsembleFn) -> EnsembleFn:
    """``(tensordict, params) -> outputs`` of every Q net in one forward of ``network``.

    ``expanded_input``: the tensordict carries the Q-net dimension in front, each Q net's copy of
    one input (TD3Loss's ``expand``); it is evaluated once. Another per-Q-net input (never made by
    TorchRL's SAC or TD3 losses) falls back to ``vmapped``, TorchRL's own function.
    """
    in_keys = network.in_keys

    def call(tensordict: TensorDictBase, params: TensorDictBase) -> TensorDictBase:
        td = tensordict.select(*in_keys, strict=False)
        if expanded_input:
            leaves = list(td.values(True, True))
            if not all(x.stride(0) == 0 for x in leaves if x.shape[0] > 1):
                return vmapped(tensordict, params)
            td = td[0]
        # No batch dimensions: the outputs lead with the Q-net dimension the inputs do not have.
        td = TensorDict(dict(td.items()), batch_size=[], device=td.device)
        with params.to_module(network, preserve_module_state=False):
            return network(td)

    return call


class BatchedQEnsemble:
    """The first base of a TorchRL ``SACLoss`` or ``TD3Loss`` subclass whose Q ensemble is
    evaluated by one batched call (:func:`ensemble_call`), not ``vmap``."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        compat.replace_q_ensemble(self, ensemble_call)


class Agent:
    """The contract of an agent, for K seeds at once (the module docstring lists its members),
    and what SAC, TD3 and PPO share: the state of the loss, the method and the optimizers
    (``optimizers``/``seed_dims``: name -> Adam, its parameters' seed dimensions), sliced per seed.
    A subclass sets ``HOOKS``, ``policy``, ``actor``, ``loss``, ``method``, ``noise``,
    ``optimizers``, ``seed_dims``, ``health`` and writes :meth:`update`; it adds to its state
    what else it keeps (:meth:`extra_state`)."""

    HOOKS: ClassVar[frozenset[str]] = frozenset()
    policy: TensorDictModuleBase
    actor: TensorDictModuleBase
    loss: nn.Module
    method: Method
    noise: Any
    optimizers: dict[str, Optimizer]
    seed_dims: dict[str, list[int]]
    health: SeedHealth

    def __post_init__(self) -> None:
        """A dataclass subclass given no ``health``: one built for its K seeds, on its device."""
        if self.health is None:
            device = next(iter(self.optimizers.values())).param_groups[0]["params"][0].device
            self.health = SeedHealth(self.n_seeds, device)
        reads = {p.data_ptr() for p in self.actor.parameters()}
        masks = {id(p) for groups in self.method.param_groups().values() for g in groups for p in g["params"]}
        self.health.policy_params = {
            id(p)
            for optimizer in self.optimizers.values()
            for group in optimizer.param_groups
            for p in group["params"]
            if p.data_ptr() in reads or id(p) in masks
        }

    @property
    def n_seeds(self) -> int:
        return self.noise.n_seeds

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One update of every seed on ``batch`` (``[K, B]``); detached ``[K]`` metrics."""
        raise NotImplementedError

    def freeze(self, k: int, info: dict) -> None:
        """Seed ``k`` diverged: its state stops changing (:class:`SeedHealth`). What is held: its
        slice of every tensor of the state that an update changes (the loss module's networks,
        targets and SAC's entropy coefficient, the masks', the optimizers' moments), live."""
        tensors = [(v, loss_seed_dim(key)) for key, v in self.loss.state_dict().items()]
        tensors += [(v, 0) for v in self.method.state_dict().values()]
        for name, opt in self.optimizers.items():
            for i, state in opt.state_dict()["state"].items():  # live tensors, by parameter index
                tensors += [(v, self.seed_dims[name][i]) for v in state.values() if isinstance(v, Tensor)]
        views = [t.detach().narrow(d, k, 1) for t, d in tensors if d is not None and t.ndim > 0]
        self.health.freeze(k, views, info)

    def extra_state(self, k: int | None) -> dict:
        """What else the agent keeps (the whole batch's, or seed ``k``'s): none by default."""
        return {}

    def load_extra_state(self, states: list[dict]) -> None:
        """Load what :meth:`extra_state` gave, seed ``k`` from ``states[k]``."""

    def state_dict(self) -> dict:
        """The ``loss``, ``method`` and ``optimizers`` states of the whole batch, and the extra state."""
        return {
            "loss": self.loss.state_dict(),
            "method": self.method.state_dict(),
            "optimizers": {name: opt.state_dict() for name, opt in self.optimizers.items()},
            **self.extra_state(None),
        }

    def seed_state_dict(self, k: int) -> dict:
        """Seed ``k``'s part of :meth:`state_dict`, as the same agent run alone would hold it (every
        tensor of a method's ``state_dict`` leads with the seed dimension), and its divergence."""
        return {
            "loss": {key: take_seed(v, loss_seed_dim(key), k) for key, v in self.loss.state_dict().items()},
            "method": {key: take_seed(v, 0, k) for key, v in self.method.state_dict().items()},
            "optimizers": {
                name: optimizer_state(opt, self.seed_dims[name], k) for name, opt in self.optimizers.items()
            },
            "diverged": self.health.seed_state(k),
            **self.extra_state(k),
        }

    def load_seed_state_dicts(self, states: list[dict]) -> None:
        """Seed ``k`` from ``states[k]`` (what :meth:`seed_state_dict` gave)."""
        saved, expected = sorted(states[0]["optimizers"]), sorted(self.optimizers)
        if saved != expected:  # e.g. mask=shared before its mask had an optimizer of its own
            raise IncompatibleStateError(
                f"this checkpoint holds the optimizers {saved}, this version's agent has {expected}; "
                "it was written by an older version and cannot be resumed (train the run again)"
            )
        self.loss.load_state_dict(join_loss_states([s["loss"] for s in states]))
        self.method.load_state_dict(
            {key: torch.cat([s["method"][key] for s in states]) for key in states[0]["method"]}
        )
        for name, opt in self.optimizers.items():
            opt.load_state_dict(
                join_optimizer_states([s["optimizers"][name] for s in states], self.seed_dims[name])
            )
        for k, state in enumerate(states):  # a resumed batch keeps its diverged seeds frozen
            if state["diverged"] is not None:
                self.freeze(k, state["diverged"])
        self.load_extra_state(states)


def build_off_policy(
    agent: type[Agent],
    algo: Any,
    method: Method,
    env: EnvBase,
    action_spec: Any,
    device: str,
    init_generators: Sequence[torch.Generator],
    noise: Any,
    precision: Precision,
    make_actor: Callable[[Any], nn.Module],
    make_loss: Callable[[nn.Module, nn.Module], nn.Module],
) -> tuple[nn.Module, nn.Module, SoftUpdate, dict, dict, dict]:
    """What SAC and TD3 build alike, in this order (the order of the initialisation draws): the
    method's setup, the actor (``make_actor(reads)``), the Q nets, the loss (``make_loss(actor,
    q_nets)``) with its TD(0) estimator and soft target update, the method's attach, the
    optimizers (the networks', then one for each of the method's own losses). Returns ``(actor,
    loss, target_updater, optimizers, seed_dims, trained)``."""
    refuse_unheard(method, agent, algo.name)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_dim = action_spec.shape[-1]
    method.on("setup", AgentParts(obs_dim, action_dim, init_generators, noise, precision, algo.gamma, device))
    actor = make_actor(method.reads("actor", obs_dim))
    critic = method.reads("critic", obs_dim)
    q_nets = make_q_networks(critic.dim, action_dim, algo, critic.key, critic.module, init_generators, device)
    loss = make_loss(actor, q_nets)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=algo.gamma)
    target_updater = SoftUpdate(loss, tau=algo.tau)
    method.on("attach", loss)
    # One forward, one backward, then every step (as TorchRL's SAC example); a mask both losses
    # train (mask=shared) is stepped once, by its own optimizer, on the sum of their gradients.
    networks = {
        "critic": (trainable(loss.qvalue_network_params), 1, algo.critic_lr),
        "actor": (trainable(loss.actor_network_params), 0, algo.actor_lr),
    }
    optimizers, seed_dims, trained = actor_critic_optimizers(networks, method)
    for name, groups in method.param_groups().items():
        if name not in LOSSES:  # the method's own losses (its groups beyond the networks'): an Adam each
            optimizers[name] = adam(groups)
            trained[name] = [p for g in optimizers[name].param_groups for p in g["params"]]
            seed_dims[name] = [0] * len(trained[name])
    return actor, loss, target_updater, optimizers, seed_dims, trained
