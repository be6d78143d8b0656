"""The TorchRL ``Collector`` both loops use: envs step on the CPU, the policy runs on ``device``.

Collector + replay buffer + update schedule for off-policy agents (SAC, TD3), for a seed batch.

The schedule of Appendix C.1, per seed: the first ``learning_starts`` frames use uniform random
actions and all go into the buffer; after that, one gradient update per collected frame
(``utd_ratio`` = 1). The K seeds' envs step in lockstep (one batched policy call per step) and
every update is one batched update of all K agents, each on its own replay sample. The collector
hands over ``frames_per_batch`` frames of every seed at a time, so the policy acting in the env is
at most ``frames_per_batch - 1`` updates stale (1 reproduces the paper's step-by-step loop).

A resumed run starts at the monitor's frame count, with the replay buffer as it was then; after
every collected batch the monitor may stop the loop (a SIGTERM or SIGINT:
:mod:`absmask_rl.run.jobs`).

Rollouts + epochs + minibatches for on-policy agents (PPO, Appendix C.2).

Per rollout of ``frames_per_batch`` frames of each seed: advantages once (GAE with the current
critic), then ``epochs`` passes over the rollout in ``num_minibatches`` minibatches drawn without
replacement.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from omegaconf import DictConfig
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from absmask_rl import compat
from absmask_rl.envs.env import continue_episode, resume_point
from absmask_rl.loops.replay import add_steps

if TYPE_CHECKING:
    from absmask_rl.algos.ppo import PPOAgent
    from absmask_rl.algos.sac import SACAgent
    from absmask_rl.algos.td3 import TD3Agent
    from absmask_rl.run.monitor import TrainingMonitor


def make_collector(
    cfg: DictConfig, env: EnvBase, policy: TensorDictModuleBase, n_seeds: int, frames: int
) -> Collector:
    """``algo.frames_per_batch`` frames of each of the ``n_seeds`` seeds per batch (``[K, T]``), up to
    ``frames`` per seed (what is left of ``total_frames``, all of it but for a resumed run), stored
    on the CPU.

    Per-step work the loops do not use is off: no trajectory ids, and the same output tensordict
    every batch (the loops copy what they keep, into the replay or the rollout buffer, before the
    next batch is collected). The collector is built under ``ExplorationType.DETERMINISTIC``: it
    calls the policy once to learn its outputs, and that call must not draw from the seeds'
    exploration streams (a resumed run builds a collector again). A resumed training env
    continues its interrupted episode (:func:`~absmask_rl.envs.env.continue_episode`)."""
    if frames <= 0:  # TorchRL reads a total of 0 or less as "no limit"
        raise ValueError(f"a collector needs a positive frame budget per seed, got {frames}")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        collector = Collector(
            env,
            policy,
            frames_per_batch=cfg.algo.frames_per_batch * n_seeds,
            total_frames=frames * n_seeds,
            env_device="cpu",
            policy_device=cfg.device,
            storing_device="cpu",
            auto_register_policy_transforms=False,
            track_traj_ids=False,
            return_same_td=True,
        )
    # A resumed run continues the interrupted episode: the collector's construction reset the
    # env to that episode's initial state; re-step it to where the checkpoint was taken. The
    # collector has no API for this (its own load_state_dict starts a fresh trajectory), so its
    # carrier, the tensordict it steps from, is updated in place.
    point = resume_point(env)
    if point is not None:
        compat.collector_carrier(collector).update(continue_episode(env, compat.collector_carrier(collector)))
        point.watch(collector)  # a checkpoint saves its carrier
    return collector


def shutdown(collector: Collector) -> None:
    """Shut ``collector`` down, keeping its last carrier for the final checkpoint and its env
    open (the run closes it once its last checkpoint is written)."""
    env = getattr(collector, "env", None)  # gone when the collector failed mid-rollout
    point = None if env is None else resume_point(env)
    if point is not None:
        point.release()
    collector.shutdown(close_env=False)


def train_off_policy(
    cfg: DictConfig,
    env: EnvBase,
    agent: SACAgent | TD3Agent,
    monitor: TrainingMonitor,
    replay: TensorDictReplayBuffer,
) -> None:
    frames = monitor.frames
    if frames >= cfg.total_frames:  # a resume of a run stopped at its last frame
        monitor.finish(frames)
        return
    # Read once: a DictConfig lookup costs microseconds, and the loop below runs once per frame.
    learning_starts, utd_ratio = int(cfg.algo.learning_starts), int(cfg.algo.utd_ratio)
    device = torch.device(cfg.device)
    agent.policy.warmup = frames < learning_starts
    collector = make_collector(cfg, env, agent.policy, agent.n_seeds, cfg.total_frames - frames)
    try:
        for data in collector:  # [K, T]: T steps of every seed
            add_steps(replay, data)
            new_frames = data.shape[-1]
            frames += new_frames
            agent.policy.warmup = frames < learning_starts  # for the next batch
            if frames > learning_starts:
                for _ in range(new_frames * utd_ratio):
                    batch = replay.sample()  # on the CPU: the replay's storing device
                    monitor.add_update(agent.update(batch if device.type == "cpu" else batch.to(device)))
            monitor.after_batch(data, frames)
    finally:
        shutdown(collector)
    monitor.finish(frames)


def train_on_policy(
    cfg: DictConfig, env: EnvBase, agent: PPOAgent, monitor: TrainingMonitor, replay: None = None
) -> None:
    """Every seed of the batch in lockstep: ``[K, T]`` rollouts, each seed's own advantages and
    minibatches (:class:`~absmask_rl.algos.ppo.SeedMinibatches`). A resumed run starts at
    the monitor's frame count; a SIGTERM or SIGINT stops the loop after a rollout's updates
    (the monitor raises it)."""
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
            for _ in range(cfg.algo.epochs):
                for minibatch in agent.minibatches.epoch(rollout):
                    monitor.add_update(agent.update(minibatch))
            monitor.after_batch(data, frames)
    finally:
        shutdown(collector)
    monitor.finish(frames)
