"""Collector + replay buffer + update schedule for off-policy agents (SAC, TD3).

The schedule of Appendix C.1: the first ``learning_starts`` frames use uniform random actions and
all go into the buffer; after that, one gradient update per collected frame (``utd_ratio`` = 1).
The collector hands over ``frames_per_batch`` frames at a time, so the policy acting in the env is
at most ``frames_per_batch - 1`` updates stale (1 reproduces the paper's step-by-step loop).
"""

from __future__ import annotations

from omegaconf import DictConfig
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase

from absmask_rl.algos.sac import SACAgent
from absmask_rl.algos.td3 import TD3Agent
from absmask_rl.loops.collection import make_collector
from absmask_rl.monitor import TrainingMonitor


def make_replay_buffer(algo: DictConfig, total_frames: int, device: str) -> TensorDictReplayBuffer:
    """Uniform replay of ``min(buffer_size, total_frames)`` transitions, stored on ``device``."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(min(algo.buffer_size, total_frames), device=device),
        batch_size=algo.batch_size,
    )


def train_off_policy(
    cfg: DictConfig, env: EnvBase, agent: SACAgent | TD3Agent, monitor: TrainingMonitor
) -> None:
    algo = cfg.algo
    collector = make_collector(cfg, env, agent.policy, init_random_frames=algo.learning_starts)
    buffer = make_replay_buffer(algo, cfg.total_frames, cfg.device)
    frames = 0
    try:
        for data in collector:
            data = data.reshape(-1)
            buffer.extend(data)
            frames += data.numel()
            if frames > algo.learning_starts:
                for _ in range(data.numel() * algo.utd_ratio):
                    monitor.add_update(agent.update(buffer.sample()))
            monitor.after_batch(data, frames)
    finally:
        collector.shutdown()
    monitor.finish(frames)
