"""Mask methods and baselines behind one protocol, :class:`~absmask_rl.methods.base.Method`:
the paper's input mask in its routings, MaDi, stochastic gates, group lasso, DeepMDP and DBC, and
any method a user registers (:func:`~absmask_rl.methods.registry.register_method`) or names by
``mask._target_``."""

from absmask_rl.methods.base import AgentParts, Method, MethodConfig, MethodContext
from absmask_rl.methods.registry import METHODS, make_method, register_method

__all__ = [
    "AgentParts",
    "METHODS",
    "Method",
    "MethodConfig",
    "MethodContext",
    "make_method",
    "register_method",
]
