"""The built-in algorithms' agent builders, ``(cfg, method, env, seeds) -> agent``: each seed's
streams handed to the algorithm's ``make_*`` factory (:mod:`absmask_rl.algos`). Named by import
path in the ``builder`` of the algo schemas (:mod:`absmask_rl.run.config`), so checking a config
imports none of them."""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from torchrl.envs import TransformedEnv

from absmask_rl.algos.agent import Precision
from absmask_rl.algos.ppo import make_ppo
from absmask_rl.algos.sac import make_sac
from absmask_rl.algos.td3 import make_td3
from absmask_rl.methods.base import Method
from absmask_rl.modules.networks import SeedNoise
from absmask_rl.run.seeding import Seeds


def _off_policy(make, cfg: DictConfig, method: Method, env: TransformedEnv, seeds: list[Seeds]):
    device = cfg.device
    init = [s.generator("init") for s in seeds]
    noise = SeedNoise([s.generator("exploration", device) for s in seeds])
    precision = Precision(cfg.precision, torch.device(device).type)
    return make(cfg.algo, method, env, device, init, noise, precision)


def sac(cfg: DictConfig, method: Method, env: TransformedEnv, seeds: list[Seeds]):
    return _off_policy(make_sac, cfg, method, env, seeds)


def td3(cfg: DictConfig, method: Method, env: TransformedEnv, seeds: list[Seeds]):
    return _off_policy(make_td3, cfg, method, env, seeds)


def ppo(cfg: DictConfig, method: Method, env: TransformedEnv, seeds: list[Seeds]):
    return make_ppo(
        cfg.algo,
        method,
        env,
        cfg.device,
        cfg.total_frames,
        [s.generator("init") for s in seeds],
        SeedNoise([s.generator("exploration", cfg.device) for s in seeds]),
        [s.generator("replay") for s in seeds],  # PPO's replay: its minibatch permutations
    )
