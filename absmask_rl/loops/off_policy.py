"""Collector + replay buffer + update schedule for off-policy agents (SAC, TD3), for a seed batch.

The schedule of Appendix C.1, per seed: the first ``learning_starts`` frames use uniform random
actions and all go into the buffer; after that, one gradient update per collected frame
(``utd_ratio`` = 1). The K seeds' envs step in lockstep (one batched policy call per step) and
every update is one batched update of all K agents, each on its own replay sample. The collector
hands over ``frames_per_batch`` frames of every seed at a time, so the policy acting in the env is
at most ``frames_per_batch - 1`` updates stale (1 reproduces the paper's step-by-step loop).
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig
from torchrl.envs import EnvBase

from absmask_rl.algos.sac import SACAgent
from absmask_rl.algos.td3 import TD3Agent
from absmask_rl.loops.collection import make_collector
from absmask_rl.loops.replay import add_steps, make_replay_buffer
from absmask_rl.monitor import TrainingMonitor
from absmask_rl.seeding import Seeds


def train_off_policy(
    cfg: DictConfig,
    env: EnvBase,
    agent: SACAgent | TD3Agent,
    monitor: TrainingMonitor,
    seeds: Sequence[Seeds],
) -> None:
    algo = cfg.algo
    n_seeds = len(seeds)
    agent.policy.warmup = algo.learning_starts > 0
    collector = make_collector(cfg, env, agent.policy, n_seeds)
    buffer = make_replay_buffer(algo, cfg.total_frames, cfg.device, [s.generator("replay") for s in seeds])
    frames = 0
    try:
        for data in collector:  # [K, T]: T steps of every seed
            add_steps(buffer, data)
            new_frames = data.shape[-1]
            frames += new_frames
            agent.policy.warmup = frames < algo.learning_starts  # for the next batch
            if frames > algo.learning_starts:
                for _ in range(new_frames * algo.utd_ratio):
                    monitor.add_update(agent.update(buffer.sample()))
            monitor.after_batch(data, frames)
    finally:
        collector.shutdown()
    monitor.finish(frames)
