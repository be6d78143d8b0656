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
from importlib.metadata import version
from typing import Any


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
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.envs import VecNormV2  # noqa: E402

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
