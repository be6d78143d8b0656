"""DeepMind Control Suite envs with the paper's distractors, built from TorchRL transforms.

Transform order (``make_env``): scale velocities (the released code's per-task constant) ->
float32 -> concatenate DMC's observation dict in spec order -> append distractors -> episode return.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torchrl.envs import (
    CatTensors,
    ClipTransform,
    Compose,
    DMControlEnv,
    DoubleToFloat,
    EnvBase,
    ObservationNorm,
    RewardSum,
    SerialEnv,
    Transform,
    TransformedEnv,
)

from absmask_rl.envs.distractors import (
    OBSERVATION_KEY,
    DistractorRanges,
    Distractors,
    input_labels,
    relevant_labels,
    sample_distractor_parameters,
)


@dataclass(frozen=True)
class TaskSpec:
    """A DMC task and the released code's velocity scaling (``velocity`` keys divided by it)."""

    domain: str
    task: str
    velocity_scale: float = 1.0


def make_base_env(task: TaskSpec, seed: int) -> EnvBase:
    """One bare DMC env, seeded (DMC's own RNG drives its initial states)."""
    env = DMControlEnv(task.domain, task.task)
    env.set_seed(seed)
    return env


def make_env(
    task: TaskSpec,
    n_controllable: int,
    n_uncontrollable: int,
    seed: int,
    parameter_generator: torch.Generator,
    noise_generator: torch.Generator,
    ranges: DistractorRanges = DistractorRanges(),
    num_envs: int = 1,
    relevant_transforms: Sequence[Transform] = (),
    clip_actions: bool = False,
    reward_transforms: Sequence[Transform] = (),
) -> TransformedEnv:
    """The env the agent sees: ``observation = (x_rel, x_con, x_unc)`` as one float32 vector.

    The distractor parameters are drawn here from ``parameter_generator``; per-step noise comes
    from ``noise_generator``. ``num_envs > 1`` gives a ``SerialEnv`` whose sub-envs share one set
    of parameters (batched evaluation). ``env.input_labels`` names every observation dimension.

    ``relevant_transforms`` act on the relevant observation before the distractors are appended
    (PPO's normalisation); ``clip_actions`` clips the action the physics (and the controllable
    distractors) see to the bounds while the agent keeps its sampled one; ``reward_transforms``
    come after ``RewardSum``, so ``episode_reward`` is always the task's own return.
    """
    if num_envs == 1:
        base: EnvBase = make_base_env(task, seed)
    else:
        base = SerialEnv(num_envs, _env_factory(task, seed))
        base.set_seed(seed)
    keys = list(base.observation_spec.keys())
    distractors = sample_distractor_parameters(
        n_controllable, n_uncontrollable, base.action_spec.shape[-1], parameter_generator, ranges
    )
    transforms = []
    velocity_keys = [k for k in keys if "velocity" in k]
    if velocity_keys and task.velocity_scale != 1.0:
        transforms.append(
            ObservationNorm(
                loc=0.0, scale=1.0 / task.velocity_scale, in_keys=velocity_keys, standard_normal=False
            )
        )
    transforms += [
        DoubleToFloat(in_keys=[*keys, "reward"], in_keys_inv=["action"]),
        CatTensors(keys, OBSERVATION_KEY, sort=False, unsqueeze_if_oor=True),
        *relevant_transforms,
        Distractors(distractors, noise_generator, ranges),
        RewardSum(),
    ]
    if clip_actions:
        space = base.action_spec.space
        low, high = float(space.low.min()), float(space.high.max())
        transforms.append(ClipTransform(in_keys_inv=["action"], low=low, high=high))
    transforms += list(reward_transforms)
    env = TransformedEnv(base, Compose(*transforms))
    relevant = relevant_labels(base.observation_spec, keys, batch_ndim=len(base.batch_size))
    env.input_labels = input_labels(relevant, distractors.n_controllable, distractors.n_uncontrollable)
    return env


def _env_factory(task: TaskSpec, seed: int) -> Callable[[], EnvBase]:
    def factory() -> EnvBase:
        return make_base_env(task, seed)

    return factory


def distractor_transform(env: TransformedEnv) -> Distractors:
    """The env's :class:`Distractors` transform."""
    for t in env.transform:
        if isinstance(t, Distractors):
            return t
    raise LookupError("env has no Distractors transform")
