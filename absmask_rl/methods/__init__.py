"""Mask methods and baselines behind one protocol, :class:`~absmask_rl.methods.base.Method`:
the paper's input mask in its routings, MaDi, stochastic gates, group lasso, DeepMDP and DBC, and
any method a user registers (:func:`~absmask_rl.methods.registry.register_method`) or names by
``mask._target_``.

The names below are imported when first used (PEP 562): importing a light submodule
(:mod:`~absmask_rl.methods.configs`, :mod:`~absmask_rl.methods.registry`) imports no torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_NAMES = {
    "base": ("AgentParts", "Method", "MethodContext", "Reads"),
    "configs": ("MethodConfig",),
    "registry": ("METHODS", "make_method", "register_method"),
}
_WHERE = {name: f"{__name__}.{module}" for module, names in _NAMES.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)
