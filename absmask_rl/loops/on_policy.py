"""Rollouts + epochs + minibatches for on-policy agents (PPO, Appendix C.2).

Per rollout of ``frames_per_batch`` frames: advantages once (GAE with the current critic), then
``epochs`` passes over the rollout in ``num_minibatches`` minibatches drawn without replacement.
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import EnvBase

from absmask_rl import interrupts
from absmask_rl.algos.ppo import PPOAgent
from absmask_rl.loops.collection import make_collector
from absmask_rl.monitor import TrainingMonitor


def train_on_policy(
    cfg: DictConfig, env: EnvBase, agent: PPOAgent, monitor: TrainingMonitor, replay: None = None
) -> None:
    """One seed (``batch_seeds=1``; the config check rejects more for PPO). A resumed run starts at
    the monitor's frame count; a SIGTERM or SIGINT stops the loop after a rollout's updates."""
    algo = cfg.algo
    frames = monitor.frames
    collector = make_collector(cfg, env, agent.policy, frames=cfg.total_frames - frames)
    rollout = TensorDictReplayBuffer(
        storage=LazyTensorStorage(algo.frames_per_batch, device=cfg.device),
        sampler=SamplerWithoutReplacement(),
        batch_size=algo.frames_per_batch // algo.num_minibatches,
    )
    try:
        for data in collector:  # [1, T]
            frames += data.shape[-1]
            with torch.no_grad():
                advantaged = agent.advantage(data.to(cfg.device))
            rollout.empty()
            rollout.extend(advantaged.reshape(-1))
            for _ in range(algo.epochs):
                for _ in range(algo.num_minibatches):
                    monitor.add_update(agent.update(rollout.sample()))
            monitor.after_batch(data, frames)
            interrupts.check()
    finally:
        collector.shutdown()
    monitor.finish(frames)
