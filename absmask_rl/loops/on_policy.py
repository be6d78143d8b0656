"""Rollouts + epochs + minibatches for on-policy agents (PPO, Appendix C.2).

Per rollout of ``frames_per_batch`` frames of each seed: advantages once (GAE with the current
critic), then ``epochs`` passes over the rollout in ``num_minibatches`` minibatches drawn without
replacement.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from omegaconf import DictConfig
from torchrl.envs import EnvBase

from absmask_rl.loops.collection import make_collector, shutdown

if TYPE_CHECKING:  # what the loop is handed; the run lifecycle builds it
    from absmask_rl.algos.ppo import PPOAgent
    from absmask_rl.run.monitor import TrainingMonitor


def train_on_policy(
    cfg: DictConfig, env: EnvBase, agent: PPOAgent, monitor: TrainingMonitor, replay: None = None
) -> None:
    """Every seed of the batch in lockstep: ``[K, T]`` rollouts, each seed's own advantages and
    minibatches (:class:`~absmask_rl.algos.ppo.SeedMinibatches`). A resumed run starts at
    the monitor's frame count; a SIGTERM or SIGINT stops the loop after a rollout's updates
    (the monitor raises it)."""
    algo = cfg.algo
    frames = monitor.frames
    left = cfg.total_frames - frames
    if left <= 0:  # a resume of a run stopped at its last frame
        monitor.finish(frames)
        return
    collector = make_collector(cfg, env, agent.policy, n_seeds=agent.n_seeds, frames=left)
    try:
        for data in collector:  # [K, T]
            frames += data.shape[-1]
            with torch.no_grad():
                rollout = agent.advantage(data.to(cfg.device))
            for _ in range(algo.epochs):
                for minibatch in agent.minibatches.epoch(rollout):
                    monitor.add_update(agent.update(minibatch))
            monitor.after_batch(data, frames)
    finally:
        shutdown(collector)
    monitor.finish(frames)
