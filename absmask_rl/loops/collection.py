"""The TorchRL ``Collector`` both loops use: envs step on the CPU, the policy runs on ``device``."""

from __future__ import annotations

from omegaconf import DictConfig
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from absmask_rl.envs.env import continue_episode, resume_point


def make_collector(
    cfg: DictConfig, env: EnvBase, policy: TensorDictModuleBase, n_seeds: int = 1, frames: int | None = None
) -> Collector:
    """``algo.frames_per_batch`` frames of each of the ``n_seeds`` seeds per batch (``[K, T]``), up to
    ``frames`` per seed (``total_frames``; what is left of it for a resumed run), stored on the CPU.

    Per-step work the loops do not use is off: no trajectory ids, and the same output tensordict
    every batch (the loops copy what they keep, into the replay or the rollout buffer, before the
    next batch is collected). The collector is built under ``ExplorationType.DETERMINISTIC``: it
    calls the policy once to learn its outputs, and that call must not draw from the seeds'
    exploration streams (a resumed run builds a collector again). A resumed training env
    continues its interrupted episode (:func:`~absmask_rl.envs.env.continue_episode`)."""
    frames = cfg.total_frames if frames is None else frames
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
        collector._carrier.update(continue_episode(env, collector._carrier))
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
