"""Algorithms by name: the agent an ``algo.name`` builds and the loop an ``algo.family`` runs.

``algo.name`` maps to a builder ``(cfg, method, env, seeds) -> agent`` (:data:`AGENTS`) and
``algo.family`` to a training loop (:data:`LOOPS`): ``off_policy`` (collector, replay, updates)
or ``on_policy`` (rollouts, epochs of minibatches). A plugin adds its own algorithm with
:func:`register_algorithm` (and its ``conf/algo/<name>.yaml`` on ``hydra.searchpath``); the agent
it builds is driven by the loop of its family, and is handed the run's method
(:class:`~absmask_rl.methods.base.Method`) to put in front of its networks.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from absmask_rl.algos.configs import PPOConfig, SACConfig, TD3Config


class EntryPoint:
    """A callable named by its import path (``"module:function"``), imported on its first call,
    as Gymnasium's ``entry_point`` strings are: the tables below name every built-in algorithm
    and loop without importing torch, so ``run.py`` checks ``algo.name`` and ``algo.family`` in
    a second."""

    def __init__(self, path: str) -> None:
        self.path = path

    def load(self) -> Callable:
        module, _, attr = self.path.partition(":")
        return getattr(importlib.import_module(module), attr)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.load()(*args, **kwargs)

    def __repr__(self) -> str:
        return f"EntryPoint({self.path!r})"


AGENTS: dict[str, Callable] = {
    name: EntryPoint(f"absmask_rl.run.agent_builders:{name}") for name in ("sac", "td3", "ppo")
}
LOOPS: dict[str, Callable] = {
    "off_policy": EntryPoint("absmask_rl.loops.training:train_off_policy"),
    "on_policy": EntryPoint("absmask_rl.loops.training:train_on_policy"),
}
SCHEMAS: dict[str, type | None] = {"sac": SACConfig, "td3": TD3Config, "ppo": PPOConfig}


def register_algorithm(name: str, build: Callable, schema: type | None = None) -> Callable:
    """Make ``algo.name=<name>`` build its agent with ``build(cfg, method, env, seeds)``;
    ``schema``: the dataclass its ``algo`` entry is checked against (``None``: unchecked)."""
    AGENTS[name] = build
    SCHEMAS[name] = schema
    return build


def register_loop(family: str, loop: Callable) -> Callable:
    """Make ``algo.family=<family>`` train with ``loop(cfg, env, agent, monitor, replay)``."""
    LOOPS[family] = loop
    return loop
