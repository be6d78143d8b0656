"""Algorithms by name: the agent an ``algo.name`` builds and the loop an ``algo.family`` runs.

``algo.name`` maps to a builder ``(cfg, method, env, seeds) -> agent`` (:data:`AGENTS`) and
``algo.family`` to a training loop (:data:`LOOPS`): ``off_policy`` (collector, replay, updates)
or ``on_policy`` (rollouts, epochs of minibatches). A plugin adds its own algorithm with
:func:`register_algorithm` (and its ``conf/algo/<name>.yaml`` on ``hydra.searchpath``); the agent
it builds is driven by the loop of its family, and is handed the run's method
(:class:`~absmask_rl.methods.base.Method`) to put in front of its networks.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from omegaconf import DictConfig
from torchrl.envs import TransformedEnv

from absmask_rl.algos.configs import PPOConfig, SACConfig, TD3Config
from absmask_rl.algos.ppo import make_ppo
from absmask_rl.algos.precision import Precision
from absmask_rl.algos.sac import make_sac
from absmask_rl.algos.td3 import make_td3
from absmask_rl.loops.off_policy import train_off_policy
from absmask_rl.loops.on_policy import train_on_policy
from absmask_rl.methods.base import Method
from absmask_rl.modules.seed_noise import SeedNoise
from absmask_rl.run.seeding import Seeds


def _off_policy_agent(make):
    def build(cfg: DictConfig, method: Method, env: TransformedEnv, seeds: list[Seeds]):
        device = cfg.device
        init = [s.generator("init") for s in seeds]
        noise = SeedNoise([s.generator("exploration", device) for s in seeds])
        precision = Precision(cfg.precision, torch.device(device).type)
        return make(cfg.algo, method, env, device, init, noise, precision)

    return build


AGENTS: dict[str, Callable] = {
    "sac": _off_policy_agent(make_sac),
    "td3": _off_policy_agent(make_td3),
    "ppo": lambda cfg, method, env, seeds: make_ppo(
        cfg.algo,
        method,
        env,
        cfg.device,
        cfg.total_frames,
        [s.generator("init") for s in seeds],
        SeedNoise([s.generator("exploration", cfg.device) for s in seeds]),
        [s.generator("replay") for s in seeds],  # PPO's replay: its minibatch permutations
    ),
}
LOOPS: dict[str, Callable] = {"off_policy": train_off_policy, "on_policy": train_on_policy}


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
