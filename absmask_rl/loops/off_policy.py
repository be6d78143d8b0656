"""Collector + replay buffer + update schedule for off-policy agents (SAC, TD3), for a seed batch.

The schedule of Appendix C.1, per seed: the first ``learning_starts`` frames use uniform random
actions and all go into the buffer; after that, one gradient update per collected frame
(``utd_ratio`` = 1). The K seeds' envs step in lockstep (one batched policy call per step) and
every update is one batched update of all K agents, each on its own replay sample. The collector
hands over ``frames_per_batch`` frames of every seed at a time, so the policy acting in the env is
at most ``frames_per_batch - 1`` updates stale (1 reproduces the paper's step-by-step loop).

A resumed run starts at the monitor's frame count, with the replay buffer as it was then; after
every collected batch the monitor may stop the loop (a SIGTERM or SIGINT:
:mod:`absmask_rl.run.jobs`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from omegaconf import DictConfig
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import EnvBase

from absmask_rl.loops.collection import make_collector, shutdown
from absmask_rl.loops.replay import add_steps

if TYPE_CHECKING:  # what the loop is handed; the run lifecycle builds it
    from absmask_rl.algos.sac import SACAgent
    from absmask_rl.algos.td3 import TD3Agent
    from absmask_rl.run.monitor import TrainingMonitor


def train_off_policy(
    cfg: DictConfig,
    env: EnvBase,
    agent: SACAgent | TD3Agent,
    monitor: TrainingMonitor,
    replay: TensorDictReplayBuffer,
) -> None:
    algo = cfg.algo
    frames = monitor.frames
    if frames >= cfg.total_frames:  # a resume of a run stopped at its last frame
        monitor.finish(frames)
        return
    agent.policy.warmup = frames < algo.learning_starts
    collector = make_collector(cfg, env, agent.policy, agent.n_seeds, cfg.total_frames - frames)
    try:
        for data in collector:  # [K, T]: T steps of every seed
            add_steps(replay, data)
            new_frames = data.shape[-1]
            frames += new_frames
            agent.policy.warmup = frames < algo.learning_starts  # for the next batch
            if frames > algo.learning_starts:
                for _ in range(new_frames * algo.utd_ratio):
                    monitor.add_update(agent.update(replay.sample().to(cfg.device)))
            monitor.after_batch(data, frames)
    finally:
        shutdown(collector)
    monitor.finish(frames)
