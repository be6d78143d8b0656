"""Real agents on real reacher-hard data, as ``run.py`` builds them, for one seed or a batch."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict

from absmask_rl.envs.env import make_env
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.loops.replay import STORED_KEYS
from absmask_rl.run.config import agent_builder
from absmask_rl.run.seeding import derive_seeds
from absmask_rl.run.train import build_method
from tests.conftest import compose_config

REACHER = TaskSpec("reacher", "hard")


def reacher_env(seeds: Sequence[int], n_con: int = 3, n_unc: int = 3, task: TaskSpec = REACHER, **options):
    """reacher-hard (or ``task``) with ``n_con + n_unc`` distractors, one sub-env per seed."""
    s = [derive_seeds(seed) for seed in seeds]
    return make_env(
        task,
        n_con,
        n_unc,
        [x.train_env for x in s],
        [x.generator("train_distractors") for x in s],
        [x.generator("train_noise") for x in s],
        **options,
    )


def make_agent(algo: str, mode: str, seeds: Sequence[int] = (0,), overrides: Sequence[str] = ()):
    """An agent of every seed in ``seeds`` and a replay-shaped batch ``[K, 64]``: each seed's own
    64 steps of its own env with its own (warm) policy."""
    cfg = compose_config([f"algo={algo}", f"mask={mode}", "algo.hidden_sizes=[32,32]", *overrides])
    derived = [derive_seeds(s) for s in seeds]
    torch.manual_seed(derived[0].torch)
    env = reacher_env(seeds)
    masks = build_method(cfg, len(env.input_labels), derived)
    agent = agent_builder(cfg.algo)(cfg, masks, env, derived)
    agent.policy.warmup = False
    with torch.no_grad():
        batch = env.rollout(64, agent.policy).select(*STORED_KEYS)
    return agent, masks, batch


def seed_slice(batch: TensorDict, k: int) -> TensorDict:
    """Seed ``k``'s rows of a ``[K, B]`` batch as a batch of one seed, ``[1, B]``."""
    return batch[k : k + 1].clone()
