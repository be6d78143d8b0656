"""DeepMind Control Suite envs with the paper's distractors, for a batch of seeds.

``make_env`` builds, on :class:`DMCBatch` (the lean batched DMC env: velocity scaling, float32 and
the concatenated observation happen inside it), the transforms ``[relevant-input transforms] ->
append distractors -> episode return [-> action clipping, reward transforms]``. Its sub-envs are
seed-major: seed ``k`` of the batch owns ``envs_per_seed`` consecutive sub-envs, seeded from its
own env seed, with its own distractor parameters and noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torchrl.envs import ClipTransform, Compose, RewardSum, Transform, TransformedEnv

from absmask_rl.envs.distractors import (
    DistractorRanges,
    Distractors,
    input_labels,
    sample_distractor_parameters,
)
from absmask_rl.envs.dmc_batch import DMCBatch
from absmask_rl.envs.snapshot import ResetSnapshot


@dataclass(frozen=True)
class TaskSpec:
    """A DMC task and the released code's velocity scaling (``velocity`` keys divided by it)."""

    domain: str
    task: str
    velocity_scale: float = 1.0


def sub_env_seeds(env_seeds: Sequence[int], envs_per_seed: int) -> list[int]:
    """DMC seeds of every sub-env, seed-major: seed ``k``'s ``j``-th sub-env gets ``env_seeds[k] + j``."""
    return [(int(s) + j) % 2**32 for s in env_seeds for j in range(envs_per_seed)]


def make_env(
    task: TaskSpec,
    n_controllable: int,
    n_uncontrollable: int,
    env_seeds: Sequence[int],
    parameter_generators: Sequence[torch.Generator],
    noise_generators: Sequence[torch.Generator],
    ranges: DistractorRanges = DistractorRanges(),
    envs_per_seed: int = 1,
    relevant_transforms: Sequence[Transform] = (),
    clip_actions: bool = False,
    reward_transforms: Sequence[Transform] = (),
    snapshot: bool = False,
) -> TransformedEnv:
    """The env K seeds see (``K = len(env_seeds)``): ``observation = (x_rel, x_con, x_unc)``, one
    float32 vector per sub-env, batch ``[K * envs_per_seed]``.

    Seed ``k``'s distractor parameters are drawn here from ``parameter_generators[k]`` and its
    per-step noise comes from ``noise_generators[k]``; its sub-envs (an evaluation's episodes)
    share them. ``env.input_labels`` names every observation dimension.

    ``relevant_transforms`` act on the relevant observation before the distractors are appended
    (PPO's normalisation); ``clip_actions`` clips the action the physics (and the controllable
    distractors) see to the bounds while the agent keeps its sampled one; ``reward_transforms``
    come after ``RewardSum``, so ``episode_reward`` is always the task's own return. ``snapshot``:
    a :class:`ResetSnapshot` first records the env's state before every reset (training envs,
    for checkpoints).
    """
    if not len(env_seeds) == len(parameter_generators) == len(noise_generators):
        raise ValueError("one env seed, parameter generator and noise generator per seed of the batch")
    base = DMCBatch(task.domain, task.task, sub_env_seeds(env_seeds, envs_per_seed), task.velocity_scale)
    action_dim = base.action_spec.shape[-1]
    parameters = [
        sample_distractor_parameters(n_controllable, n_uncontrollable, action_dim, g, ranges)
        for g in parameter_generators
    ]
    transforms = [
        *([ResetSnapshot()] if snapshot else []),
        *relevant_transforms,
        Distractors(parameters, noise_generators, ranges),
        RewardSum(),
    ]
    if clip_actions:
        space = base.action_spec.space
        low, high = float(space.low.min()), float(space.high.max())
        transforms.append(ClipTransform(in_keys_inv=["action"], low=low, high=high))
    transforms += list(reward_transforms)
    env = TransformedEnv(base, Compose(*transforms))
    if snapshot:
        env.transform[0].attach(env)
    env.input_labels = input_labels(base.relevant_labels, n_controllable, n_uncontrollable)
    return env


def distractor_transform(env: TransformedEnv) -> Distractors:
    """The env's :class:`Distractors` transform."""
    for t in env.transform:
        if isinstance(t, Distractors):
            return t
    raise LookupError("env has no Distractors transform")
