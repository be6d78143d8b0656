"""Every private name of TorchRL, tensordict, dm_control and torch this package uses, in one place.

Why a module of its own: ``torchrl==0.15.*`` is pinned, and a private name can change meaning in
any release without a deprecation. Each name used here is looked up once, at import, with the
signature we rely on; if a library changed it, importing this module fails in one line naming
the library, its version and the name (:class:`CompatError`), before any run starts, instead of
a result that silently differs. Nothing outside this module touches a private name of those
libraries (``tests/test_compat.py`` scans the package for them).

Each entry says why public API does not do the job.
"""

from __future__ import annotations

import inspect
import warnings
from importlib.metadata import version
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import LazyMemmapStorage
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.envs import VecNormV2
from torchrl.modules import TanhNormal
from torchrl.modules.distributions import continuous as _continuous
from torchrl.objectives import ClipPPOLoss, LossModule, SACLoss, TD3Loss


class CompatError(ImportError):
    """A private name this package relies on is gone or has another signature."""


def checked(owner: Any, name: str, library: str, params: tuple[str, ...] | None = None) -> Any:
    """``owner.name`` (looked up on the class, not an instance), checked to exist and, with
    ``params``, to take those parameters first, in that order (``self`` not counted)."""
    where = f"{getattr(owner, '__module__', '')}.{getattr(owner, '__qualname__', owner)}".strip(".")
    try:
        obj = inspect.getattr_static(owner, name)
    except AttributeError:
        raise CompatError(
            f"{library} {version(library)} has no {where}.{name}, which absmask-rl relies on "
            "(absmask_rl/compat.py); install the version pyproject.toml pins"
        ) from None
    if params is not None:
        func = obj.fget if isinstance(obj, property) else getattr(obj, "__func__", obj)
        got = tuple(p for p in inspect.signature(func).parameters if p != "self")
        if got[: len(params)] != params:
            raise CompatError(
                f"{library} {version(library)}: {where}.{name} takes {got}, absmask-rl relies on "
                f"{params} (absmask_rl/compat.py); install the version pyproject.toml pins"
            )
    return obj


# -- envs: the lockstep env's batched TensorDict, PPO's observation normaliser, the collector's carrier

checked(TensorDict, "_new_unsafe", "tensordict", ("cls", "source", "batch_size", "device"))  # a classmethod
checked(VecNormV2, "_norm", "torchrl", ("data", "loc", "var", "count"))
checked(VecNormV2, "_get_loc_scale", "torchrl", ("loc_only",))


def tensordict_unchecked(source: dict, batch_size: Any, device: Any) -> TensorDict:
    """``TensorDict(source, batch_size=..., device=...)`` without the checks of each entry (as
    TorchRL's own ``GymLikeEnv`` builds its step's output): the lockstep env builds one per batched
    step from fresh tensors of the right shape. The public constructor has no way to skip them."""
    return TensorDict._new_unsafe(source, batch_size=batch_size, device=device)


class RunningNorm(VecNormV2):
    """TorchRL's ``VecNormV2``, its variance kept non-negative. ``VecNormV2`` computes the
    variance as ``E[x^2] - E[x]^2`` in float32, which rounds below zero for an input that stays
    constant (cartpole's pole angle at the start of an episode), and its ``sqrt`` is then NaN:
    the policy's actions become NaN and MuJoCo stops the run (``mjWARN_BADCTRL``). Here ``E[x^2]``
    is read as at least ``E[x]^2``, so such an input's scale is ``eps``, as an exact variance of
    zero gives; every other input is normalised exactly as by ``VecNormV2``. Why here: the
    variance is computed inside ``_norm`` and ``_get_loc_scale`` from the private ``_loc`` and
    ``_var`` (instance attributes), and ``VecNormV2`` has no public hook for it."""

    def set_container(self, container: Any) -> None:
        """As ``VecNormV2``'s, without its warning that statistics per entry of a batched env are
        experimental: one set per sub-env (``reduce_batch_dims=False``) is what the lockstep env
        needs, and the tests hold it to PPO's results (``tests/algos/test_ppo_seed_batch.py``)."""
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Support of RunningNorm for containers with non-empty")
            super().set_container(container)

    def _norm(self, data, loc, var, count):
        return super()._norm(data, loc, var.apply(lambda v, m: torch.maximum(v, m.square()), loc), count)

    def _get_loc_scale(self, loc_only: bool = False) -> tuple:
        var = self._var
        if var is not None and self._loc is not None:
            self._var = var.apply(lambda v, m: torch.maximum(v, m.square()), self._loc)
        try:
            return super()._get_loc_scale(loc_only)
        finally:
            self._var = var


def collector_carrier(collector: Any) -> Any:
    """A TorchRL ``Collector``'s carrier, the tensordict it steps from (the observation the policy
    sees next, the episode return so far): what a checkpoint saves to continue an episode exactly.
    The collector keeps it in the instance attribute ``_carrier`` and has no public accessor
    (``Collector.state_dict`` leaves the runtime env state out)."""
    try:
        return collector._carrier
    except AttributeError:
        raise CompatError(
            f"torchrl {version('torchrl')}: a Collector has no _carrier, which absmask-rl relies on "
            "(absmask_rl/compat.py); install the version pyproject.toml pins"
        ) from None


# -- core: the agents', the networks' and the loops' uses (algos/, modules/, loops/) ---------------

_ERASE_CACHE = checked(LossModule, "_erase_cache", "torchrl", ())
_CLIP_BOUNDS = checked(ClipPPOLoss, "_clip_bounds", "torchrl")
_STORAGE_INIT = checked(LazyMemmapStorage, "_init", "torchrl", ("data",))
_DYNAMO = torch._dynamo  # the compiler's config and counters (torch.compiler has neither)


def erase_loss_cache(loss: LossModule) -> None:
    """Drop a TorchRL loss's cached derived parameter sets (its detached critic): a bf16 copy lent
    to the loss must be what they derive from inside the block. No public API: TorchRL caches them
    with ``_cache_values`` and clears them only on its own parameter updates."""
    loss._erase_cache()


def clip_bounds(loss: ClipPPOLoss) -> tuple:
    """``ClipPPOLoss``'s ``(log(1 - eps), log(1 + eps))``, as its own clipping uses them (the
    public ``clip_epsilon`` is a buffer whose bounds TorchRL derives privately)."""
    return loss._clip_bounds


def set_found_inf(optimizer: torch.optim.Optimizer, found_inf: torch.Tensor) -> None:
    """A fused Adam skips its next step where ``found_inf`` is 1, on the device: the attribute
    ``GradScaler`` sets for it (no public API skips a step without a host sync)."""
    optimizer.found_inf = found_inf


def amx_tile_supported() -> bool:
    """Whether this CPU has AMX tiles: torch's own CPU probe (no public one exists)."""
    return bool(getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)())


def dynamo_config():
    """``torch._dynamo.config`` (its ``recompile_limit``; ``torch.compiler`` has no setter)."""
    return _DYNAMO.config


def dynamo_counters():
    """``torch._dynamo.utils.counters``: graphs compiled, frames, graph breaks (no public API)."""
    return _DYNAMO.utils.counters


def storage_tensors(storage: LazyMemmapStorage):
    """A ``LazyMemmapStorage``'s tensordict of memory-mapped tensors (no public accessor)."""
    return storage._storage


def set_storage(storage: LazyMemmapStorage, tensors, length: int) -> None:
    """Give a ``LazyMemmapStorage`` existing files as its tensors, holding ``length`` rows (a resumed
    run maps the files it wrote; TorchRL's ``loads`` copies them instead)."""
    storage._storage = tensors
    storage.initialized = True
    storage._len = length


_SAFE_TANH = checked(_continuous, "SafeTanhTransform", "torchrl")
checked(TanhNormal, "update", "torchrl", ("loc", "scale"))


def tanh_normal_unit_bounds(
    dist: TanhNormal, loc: torch.Tensor, scale: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> None:
    """Initialise ``dist`` as ``TanhNormal(loc, scale, low=low, high=high)`` for bounds known to be
    ``[-1, 1]`` (a safe tanh, no affine rescaling, ``tanh_loc=False``), without TorchRL's checks of
    the bounds: its ``__init__`` reads ``(high > low).all()`` and ``(high != 1).any()`` back to the
    host for every distribution it builds (six reads per SAC update; on CUDA each a sync). The
    bounds are checked once, when the actor is built
    (:func:`absmask_rl.modules.networks.make_gaussian_actor`). Sets the attributes
    ``TanhNormal.__init__`` sets (checked at import, :data:`_TANH_NORMAL_ATTRS`), then TorchRL's
    own ``update``."""
    dist.non_trivial_max = dist.non_trivial_min = False
    dist.tanh_loc = False
    dist._event_dims = min(1, loc.ndim)
    dist.device = loc.device
    dist.upscale = 5.0
    dist.low, dist.high = low, high
    dist._t = _SAFE_TANH()
    dist.update(loc, scale)


def _tanh_normal_attrs() -> tuple[set[str], set[str]]:
    """The instance attributes of a ``TanhNormal`` built by TorchRL and by
    :func:`tanh_normal_unit_bounds` (the same, or TorchRL's ``__init__`` changed)."""
    theirs = TanhNormal(torch.zeros(1), torch.ones(1))
    ours = TanhNormal.__new__(TanhNormal)
    tanh_normal_unit_bounds(ours, torch.zeros(1), torch.ones(1), -torch.ones(1), torch.ones(1))
    return set(vars(theirs)), set(vars(ours))


_TANH_NORMAL_ATTRS = _tanh_normal_attrs()
if _TANH_NORMAL_ATTRS[0] != _TANH_NORMAL_ATTRS[1]:
    raise CompatError(
        f"torchrl {version('torchrl')}: TanhNormal.__init__ sets {sorted(_TANH_NORMAL_ATTRS[0])}, "
        f"absmask-rl relies on {sorted(_TANH_NORMAL_ATTRS[1])} (absmask_rl/compat.py); install the "
        "version pyproject.toml pins"
    )


_Q_ENSEMBLE_CALLS = {  # the loss's Q-ensemble function, and whether its input is expanded per Q net
    SACLoss: ("_vmap_qnetworkN0", False),
    TD3Loss: ("_vmap_qvalue_network00", True),
}
for _loss, (_name, _) in _Q_ENSEMBLE_CALLS.items():
    checked(_loss, "_make_vmap", "torchrl", ())  # where TorchRL builds that function, at __init__ only
checked(SACLoss, "_compute_target_v2", "torchrl", ("tensordict",))
checked(SACLoss, "_alpha", "torchrl")
checked(ClipPPOLoss, "_log_weight", "torchrl", ("tensordict", "adv_shape"))
checked(Sampler, "_empty", "torchrl", ())


def replace_q_ensemble(loss: SACLoss | TD3Loss, make_call) -> None:
    """Evaluate ``loss``'s Q ensemble with ``make_call(qvalue_network, expanded_input, vmapped)``
    instead of TorchRL's ``vmap`` function (built once, in ``__init__``; no public hook replaces it)."""
    name, expanded = next(v for cls, v in _Q_ENSEMBLE_CALLS.items() if isinstance(loss, cls))
    setattr(loss, name, make_call(loss.qvalue_network, expanded, getattr(loss, name)))


class SeedAlphaSACLoss(SACLoss):
    """``SACLoss`` with a ``[K, 1]`` ``log_alpha``: its private ``_alpha`` is read as ``[K, 1]`` in
    the actor loss and as ``[K, 1, 1]`` in the soft target (``_compute_target_v2``), the two shapes
    TorchRL multiplies it with. No public API gives an entropy coefficient per batch row. (TorchRL's
    ``_alpha`` also clamps to ``min_alpha``/``max_alpha``; both are None here, a no-op.)"""

    _alpha_view: tuple[int, ...] = (-1, 1)

    def _compute_target_v2(self, tensordict):
        self._alpha_view = (-1, 1, 1)
        try:
            return super()._compute_target_v2(tensordict)
        finally:
            self._alpha_view = (-1, 1)

    @property
    def _alpha(self) -> torch.Tensor:
        with torch.no_grad():
            return self.log_alpha.exp().view(self._alpha_view)


class LogWeightPPOLoss(ClipPPOLoss):
    """``ClipPPOLoss`` that keeps the log-weights of its latest call (``log_weights``), from its
    private ``_log_weight``: TorchRL reports one clip fraction for the whole minibatch, none per row.

    Its value-clip threshold is also read as a Python float: TorchRL tests ``if self.clip_value:``
    on the buffer twice per minibatch, a host read (on CUDA a sync) for a constant. The float goes
    in the instance ``__dict__``, which attribute lookup reads before ``nn.Module``'s buffers, so
    the buffer, and with it the loss's ``state_dict``, stays TorchRL's."""

    log_weights: torch.Tensor | None = None

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.clip_value is not None:
            self.__dict__["clip_value"] = float(self.get_buffer("clip_value"))

    def _log_weight(self, tensordict, adv_shape):
        out = super()._log_weight(tensordict, adv_shape)
        self.log_weights = out[0].detach()
        return out


class InitHookStorage(LazyMemmapStorage):
    """``LazyMemmapStorage`` that calls :meth:`on_init` once its files exist (TorchRL creates them
    in its private ``_init``, at the first write; no public hook follows it)."""

    def _init(self, data) -> None:
        super()._init(data)
        self.on_init()

    def on_init(self) -> None:
        """Called once the storage's tensors exist."""


class PlainSampler(Sampler):
    """A TorchRL ``Sampler`` without state of its own to empty: its abstract private ``_empty``
    (what ``ReplayBuffer.empty`` calls) does nothing."""

    def _empty(self) -> None:
        pass
