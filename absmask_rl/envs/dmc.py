"""Envs with distractors, for a batch of seeds, on either backend (dm_control or Gymnasium).

``make_env`` builds, on the task's :class:`~absmask_rl.envs.lockstep.LockstepEnv` (the lean
batched env: velocity scaling, float32 and the concatenated observation happen inside it), the
transforms ``[relevant-input transforms] ->
append distractors [-> projection] -> episode return [-> reward coupling, action clipping, reward
transforms]``. Its sub-envs are
seed-major: seed ``k`` of the batch owns ``envs_per_seed`` consecutive sub-envs, seeded from its
own env seed, with its own distractor parameters and noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from dm_control import suite
from tensordict import TensorDict
from torchrl.envs import ClipTransform, Compose, RewardSum, Transform, TransformedEnv

from absmask_rl.envs.distractor_family import PAPER, DistractorFamily
from absmask_rl.envs.distractor_kinds import Kind, Marginal, NoisyTV
from absmask_rl.envs.distractors import Distractors, draw_parameters, input_labels
from absmask_rl.envs.dmc_batch import DMCBatch
from absmask_rl.envs.projection import Projection, random_orthogonal
from absmask_rl.envs.reward_coupling import RewardCoupling
from absmask_rl.envs.snapshot import ResumePoint
from absmask_rl.envs.tasks import TaskSpec


def sub_env_seeds(env_seeds: Sequence[int], envs_per_seed: int) -> list[int]:
    """DMC seeds of every sub-env, seed-major: seed ``k``'s ``j``-th sub-env gets ``env_seeds[k] + j``."""
    return [(int(s) + j) % 2**32 for s in env_seeds for j in range(envs_per_seed)]


def _draw_seed(generator: torch.Generator) -> int:
    return int(torch.randint(2**31 - 1, (1,), generator=generator))


def record_relevant(task: TaskSpec, seeds: Sequence[int], frames: int) -> torch.Tensor:
    """``[K, frames, R]``: the task's relevant inputs over ``frames`` uniform-random-action steps,
    one rollout per seed (``seeds[k]`` seeds its task and its actions), for the ``marginal`` kind."""
    env = task.make_batch(seeds)
    space = env.action_spec.space
    low, high = space.low[0].numpy(), space.high[0].numpy()
    rngs = [np.random.default_rng(s) for s in seeds]
    rows = []
    for _ in range(frames):
        action = np.stack([rng.uniform(low, high) for rng in rngs]).astype(np.float32)
        td = env.step(TensorDict({"action": torch.from_numpy(action)}, env.batch_size))
        rows.append(td["next", "observation"])
    env.close()
    return torch.stack(rows, 1)


def bind_kinds(
    kinds: Sequence[Kind],
    task: TaskSpec,
    parameter_generators: Sequence[torch.Generator],
    world_generators: Sequence[torch.Generator] | None,
    envs_per_seed: int,
) -> None:
    """Give the stateful kinds what they need before their parameters are drawn: the noisy TV its
    second env (seeded from each seed's parameter generator), the marginal kind each seed's
    recorded task inputs (from its ``world`` stream, so training and evaluation share them)."""
    for kind in kinds:
        if isinstance(kind, NoisyTV) and kind.n > 0:
            domain, name = str(kind.opts["tv_domain"]), str(kind.opts["tv_task"])
            probe = suite.load(domain, name)
            tv_dim = sum(max(1, int(np.prod(v.shape))) for v in probe.observation_spec().values())
            probe.close()
            copies = math.ceil(kind.n / tv_dim)
            seeds = [_draw_seed(g) for g in parameter_generators]
            tv = DMCBatch(domain, name, sub_env_seeds(seeds, envs_per_seed * copies))
            kind.bind_tv(tv, copies, tv_dim)
        elif isinstance(kind, Marginal) and kind.n > 0:
            if world_generators is None:
                raise ValueError("the marginal kind needs world_generators (each seed's world stream)")
            seeds = [_draw_seed(g) for g in world_generators]
            kind.bind_table(record_relevant(task, seeds, int(kind.opts["marginal_frames"])))


def make_env(
    task: TaskSpec,
    n_controllable: int,
    n_uncontrollable: int,
    env_seeds: Sequence[int],
    parameter_generators: Sequence[torch.Generator],
    noise_generators: Sequence[torch.Generator],
    family: DistractorFamily = PAPER,
    envs_per_seed: int = 1,
    relevant_transforms: Sequence[Transform] = (),
    clip_actions: bool = False,
    reward_transforms: Sequence[Transform] = (),
    resumable: bool = False,
    world_generators: Sequence[torch.Generator] | None = None,
) -> TransformedEnv:
    """The env K seeds see (``K = len(env_seeds)``): ``observation = (x_rel, x_con, x_unc)``, one
    float32 vector per sub-env, batch ``[K * envs_per_seed]``.

    ``family`` picks each block's kind (the paper's by default). Seed ``k``'s distractor
    parameters are drawn here from ``parameter_generators[k]`` and its per-step noise comes from
    ``noise_generators[k]``; its sub-envs (an evaluation's episodes) share them. What is part of the
    seed's world rather than of its distractors (the ``projection`` matrix, the ``marginal``
    kind's recorded task inputs) comes from ``world_generators[k]``, which the training and the
    evaluation env of a seed draw alike. ``env.input_labels`` names every observation dimension.

    ``relevant_transforms`` act on the relevant observation before the distractors are appended
    (PPO's normalisation); ``clip_actions`` clips the action the physics (and the controllable
    distractors) see to the bounds while the agent keeps its sampled one; ``reward_transforms``
    come after ``RewardSum``, so ``episode_reward`` is always the task's own return (and so does
    the family's reward coupling). ``resumable``: a
    :class:`~absmask_rl.envs.snapshot.ResumePoint` marks a training env, whose checkpoints
    continue its episodes exactly.
    """
    if not len(env_seeds) == len(parameter_generators) == len(noise_generators):
        raise ValueError("one env seed, parameter generator and noise generator per seed of the batch")
    base = task.make_batch(sub_env_seeds(env_seeds, envs_per_seed))
    action_dim = base.action_spec.shape[-1]
    relevant_dim = len(base.relevant_labels)
    kinds = family.kinds(n_controllable, n_uncontrollable, action_dim, relevant_dim)
    bind_kinds(kinds, task, parameter_generators, world_generators, envs_per_seed)
    parameters = [draw_parameters(kinds, g) for g in parameter_generators]
    distractors = Distractors(kinds, parameters, noise_generators)
    transforms = [
        *([ResumePoint()] if resumable else []),
        *relevant_transforms,
        distractors,
        RewardSum(),
    ]
    labels = source_labels = input_labels(base.relevant_labels, kinds)
    if family.projection:
        if world_generators is None:
            raise ValueError("projection needs world_generators (each seed's world stream)")
        dim = len(labels)
        transforms.insert(
            transforms.index(distractors) + 1,
            Projection([random_orthogonal(dim, g) for g in world_generators]),
        )
        labels = [f"mixed[{i}]" for i in range(dim)]
    if family.reward_coupling != 0:
        if n_uncontrollable == 0:
            raise ValueError("reward coupling needs uncontrollable inputs (n_uncontrollable > 0)")
        transforms.append(RewardCoupling(distractors, family.reward_coupling))
    if clip_actions:
        space = base.action_spec.space
        low, high = float(space.low.min()), float(space.high.max())
        transforms.append(ClipTransform(in_keys_inv=["action"], low=low, high=high))
    transforms += list(reward_transforms)
    env = TransformedEnv(base, Compose(*transforms))
    env.input_labels = labels  # what the networks see (``mixed[i]`` under a projection)
    env.source_labels = source_labels  # the inputs before any projection
    env.distractor_family = family
    return env


def distractor_transform(env: TransformedEnv) -> Distractors:
    """The env's :class:`Distractors` transform."""
    for t in env.transform:
        if isinstance(t, Distractors):
            return t
    raise LookupError("env has no Distractors transform")


def projection_transform(env: TransformedEnv) -> Projection | None:
    """The env's :class:`Projection` (``None``: the inputs are not mixed)."""
    for t in env.transform:
        if isinstance(t, Projection):
            return t
    return None
