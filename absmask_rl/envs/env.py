"""The env a run steps: K seeds' envs with distractors, on either backend (dm_control or
Gymnasium), PPO's normalisers on them, and their state for checkpoints and exact resumes.

**Building** (:func:`make_env`). On the task's :class:`~absmask_rl.envs.lockstep.LockstepEnv` (the
lean batched env: velocity scaling, float32 and the concatenated observation happen inside it),
the transforms ``[relevant-input transforms] -> append distractors [-> projection] -> episode
return [-> reward coupling, action clipping, reward transforms]``. Its sub-envs are seed-major:
seed ``k`` of the batch owns ``envs_per_seed`` consecutive sub-envs, seeded from its own env seed,
with its own distractor parameters and noise.

**PPO's normalisation** (Appendix C.2; the released code's gym wrappers). Observation: running
mean/std of the *relevant* observation only (applied before the distractors are appended), then
clipped at ``+-obs_clip``: TorchRL's ``VecNorm`` (exact running statistics, ``decay=1``; its
variance kept non-negative, :class:`~absmask_rl.compat.RunningNorm`) followed by
``ClipTransform``. Reward: divided by the running std of the discounted return, then clipped at
``+-reward_clip`` (gym's ``NormalizeReward``); no TorchRL transform scales by the *return's*
statistics, so :class:`ReturnScaling` is written here. Both keep statistics per sub-env: the
training env has one sub-env per seed of a seed batch, so each seed normalises by its own
statistics, as it would alone. The evaluation env's ``M`` sub-envs per seed get their seed's
training statistics (:func:`copy_normalization`).

**State** (:func:`env_state`, :func:`resume_state`). A resumed run must continue the very
trajectories the interrupted run was on. A checkpoint can fall mid-episode (a signal, an
evaluation interval that is not a multiple of the episode length), and with terminations
(Gymnasium's Hopper, Walker2d, Ant...) the sub-envs of a seed batch are never at an episode
boundary together. What matters then is the physics and the task's hidden state of every sub-env
(a target drawn at reset into the model), the transforms' running state (distractor values and
noise streams, normalisers) and the collector's carrier, the tensordict it steps from (the
observation the policy sees next, the episode return so far). (TorchRL's
``Collector.load_state_dict`` starts a fresh trajectory instead: "runtime environment state is not
generally serializable".) :func:`resume_state` saves the three: the base env's per-sub-env replay
record (:meth:`~absmask_rl.envs.lockstep.LockstepEnv.replay_state`: each sub-env's random state
before its latest reset, its actions since, a hash of its physics), every transform's state, and
the carrier. A resumed run builds its collector (which resets the env), then
:func:`continue_episode` replays each sub-env's episode, puts the transforms' state back over what
that reset changed and hands the carrier to the collector. :func:`env_state` is the lighter state
of an env between episodes (random streams and transforms), for evaluation envs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from dm_control import suite
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import ClipTransform, Compose, RewardSum, Transform, TransformedEnv, VecNormV2

from absmask_rl.compat import RunningNorm, collector_carrier
from absmask_rl.envs.distractors.family import PAPER, DistractorFamily
from absmask_rl.envs.distractors.kinds import Kind, Marginal, NoisyTV
from absmask_rl.envs.distractors.transform import (
    OBSERVATION_KEY,
    Distractors,
    Projection,
    RewardCoupling,
    draw_parameters,
    input_labels,
    random_orthogonal,
)
from absmask_rl.envs.lockstep import DMCBatch, make_batch
from absmask_rl.envs.tasks import TaskSpec


def sub_env_seeds(env_seeds: Sequence[int], envs_per_seed: int) -> list[int]:
    """DMC seeds of every sub-env, seed-major: seed ``k``'s ``j``-th sub-env gets ``env_seeds[k] + j``."""
    return [(int(s) + j) % 2**32 for s in env_seeds for j in range(envs_per_seed)]


def _draw_seed(generator: torch.Generator) -> int:
    return int(torch.randint(2**31 - 1, (1,), generator=generator))


def record_relevant(task: TaskSpec, seeds: Sequence[int], frames: int) -> torch.Tensor:
    """``[K, frames, R]``: the task's relevant inputs over ``frames`` uniform-random-action steps,
    one rollout per seed (``seeds[k]`` seeds its task and its actions), for the ``marginal`` kind."""
    env = make_batch(task, seeds)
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


def family_transforms(
    family: DistractorFamily,
    kinds: Sequence[Kind],
    task: TaskSpec,
    parameter_generators: Sequence[torch.Generator],
    noise_generators: Sequence[torch.Generator],
    world_generators: Sequence[torch.Generator] | None,
    envs_per_seed: int,
) -> tuple[Distractors, Projection | None, RewardCoupling | None]:
    """``family``'s transforms on ``kinds`` (:func:`make_env` and the Gymnasium env build theirs
    here), drawn in this order: first the stateful kinds get what they need before their
    parameters are drawn (the noisy TV its second env, seeded from each seed's parameter
    generator; the marginal kind each seed's recorded task inputs, from its ``world`` stream, so
    training and evaluation share them), then each seed's parameters, then the ``projection`` of
    all the inputs (from the ``world`` streams). ``None``: the family has no such transform."""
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
    parameters = [draw_parameters(kinds, g) for g in parameter_generators]
    distractors = Distractors(kinds, parameters, noise_generators)
    projection = coupling = None
    if family.projection:
        if world_generators is None:
            raise ValueError("projection needs world_generators (each seed's world stream)")
        dim = kinds[0].relevant_dim + sum(kind.n for kind in kinds)  # every input the networks see
        projection = Projection([random_orthogonal(dim, g) for g in world_generators])
    if family.reward_coupling != 0:
        if kinds[-1].n == 0:  # the uncontrollable block
            raise ValueError("reward coupling needs uncontrollable inputs (n_uncontrollable > 0)")
        coupling = RewardCoupling(distractors, family.reward_coupling)
    return distractors, projection, coupling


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
    :class:`ResumePoint` marks a training env, whose checkpoints
    continue its episodes exactly.
    """
    if not len(env_seeds) == len(parameter_generators) == len(noise_generators):
        raise ValueError("one env seed, parameter generator and noise generator per seed of the batch")
    base = make_batch(task, sub_env_seeds(env_seeds, envs_per_seed))
    action_dim = base.action_spec.shape[-1]
    relevant_dim = len(base.relevant_labels)
    kinds = family.kinds(n_controllable, n_uncontrollable, action_dim, relevant_dim)
    labels = source_labels = input_labels(base.relevant_labels, kinds)
    distractors, projection, coupling = family_transforms(
        family, kinds, task, parameter_generators, noise_generators, world_generators, envs_per_seed
    )
    if projection is not None:
        labels = [f"mixed[{i}]" for i in range(len(labels))]
    point = ResumePoint() if resumable else None
    chain = (point, *relevant_transforms, distractors, projection, RewardSum(), coupling)
    transforms = [t for t in chain if t is not None]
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


def _find(env: TransformedEnv, cls: type[Transform]) -> Transform | None:
    """``env``'s first transform of class ``cls`` (``None``: it has none)."""
    return next((t for t in getattr(env, "transform", ()) if isinstance(t, cls)), None)


def distractor_transform(env: TransformedEnv) -> Distractors:
    """The env's :class:`Distractors` transform."""
    if (t := _find(env, Distractors)) is None:
        raise LookupError("env has no Distractors transform")
    return t


def projection_transform(env: TransformedEnv) -> Projection | None:
    """The env's :class:`Projection` (``None``: the inputs are not mixed)."""
    return _find(env, Projection)


def observation_normalization(clip: float) -> list[Transform]:
    """Running standardisation of ``observation`` with exact (non-decaying) statistics of each
    sub-env (``[n_envs, obs_dim]``), then clip."""
    return [
        RunningNorm(in_keys=[OBSERVATION_KEY], decay=1.0, eps=1e-8, reduce_batch_dims=False),
        ClipTransform(in_keys=[OBSERVATION_KEY], low=-clip, high=clip),
    ]


class ReturnScaling(Transform):
    """``r / sqrt(Var[G] + eps)``, clipped, with ``G = gamma * G + r`` reset at episode starts.

    ``Var[G]`` is a running variance over every step's return of each sub-env (Welford's update);
    the statistics take the env's batch shape at its first reset.
    """

    def __init__(self, gamma: float, clip: float, eps: float = 1e-8, in_key: str = "reward") -> None:
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.gamma, self.clip, self.eps = gamma, clip, eps
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self._return: torch.Tensor | None = None
        self.frozen = False

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        if self.count.shape != (*batch, 1):
            for name in ("count", "mean", "var"):
                setattr(self, name, getattr(self, name).expand(*batch, 1).clone())
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if self._return is None or reset is None:
            self._return = torch.zeros((*batch, 1), dtype=torch.float64)
        else:
            self._return = torch.where(reset.reshape(*batch, 1), 0.0, self._return)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.in_keys[0])
        self._return = self._return * self.gamma + reward.double()
        if not self.frozen:
            self._update(self._return)
        scaled = reward / torch.sqrt(self.var + self.eps).to(reward.dtype)
        next_tensordict.set(self.out_keys[0], scaled.clamp(-self.clip, self.clip))
        return next_tensordict

    def _update(self, x: torch.Tensor) -> None:
        """One new return per sub-env (``x`` is ``[*batch, 1]``, like the statistics)."""
        total = self.count + 1
        delta = x - self.mean
        m2 = self.var * self.count + delta.pow(2) * self.count / total
        self.mean.copy_(self.mean + delta / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("ReturnScaling keeps a per-episode return: it runs inside an env, not on data.")

    def stream_state(self) -> dict:
        """Running statistics and the per-episode discounted returns (checkpoints)."""
        return {**{k: v.clone() for k, v in self.state_dict().items()}, "return": self._return}

    def load_stream_state(self, state: dict) -> None:
        """Statistics of any shape: a state taken before the first reset has them unbatched."""
        for name in ("count", "mean", "var"):
            setattr(self, name, state[name].clone())
        self._return = state["return"]


def copy_normalization(source: TransformedEnv, target: TransformedEnv) -> None:
    """Give ``target``'s (frozen) observation normaliser the running statistics of ``source``'s:
    each of ``source``'s sub-envs (one per seed) to ``target``'s ``M`` consecutive sub-envs of the
    same seed (``target`` is seed-major, ``[K * M]``)."""
    src = [t for t in source.transform if isinstance(t, VecNormV2)]
    dst = [t for t in target.transform if isinstance(t, VecNormV2)]
    per_seed = target.batch_size.numel() // source.batch_size.numel()
    for s, d in zip(src, dst, strict=True):
        state = s.state_dict()
        stats = state["_extra_state"]
        state["_extra_state"] = {
            key: v.repeat_interleave(per_seed, 0) if v.ndim > 0 else v.clone() for key, v in stats.items()
        }
        d.load_state_dict(state)
        d.freeze()


def _transform_states(env: TransformedEnv) -> dict:
    states = {}
    for i, t in enumerate(env.transform):
        if isinstance(t, (Distractors, ReturnScaling)):
            states[str(i)] = t.stream_state()
        elif isinstance(t, VecNormV2):
            states[str(i)] = _clone(dict(t.state_dict()))
    return states


def _load_transform_states(env: TransformedEnv, states: dict) -> None:
    for i, t in enumerate(env.transform):
        saved = states.get(str(i))
        if isinstance(t, (Distractors, ReturnScaling)):
            t.load_stream_state(saved)
        elif isinstance(t, VecNormV2):
            t.load_state_dict(_clone(saved))  # VecNormV2 keeps the loaded tensors and updates them


def env_state(env: TransformedEnv) -> dict:
    """The random streams of ``env``'s sub-envs (what their next resets draw) and its transforms'
    state: all a run needs to start the same episodes again."""
    return {"sub_env_rngs": env.base_env.rng_states(), "transforms": _transform_states(env)}


def _clone(x: object) -> object:
    """A copy of nested dicts of tensors (VecNorm's state has its statistics in ``_extra_state``)."""
    if isinstance(x, dict):
        return {k: _clone(v) for k, v in x.items()}
    return x.clone() if isinstance(x, torch.Tensor) else x


def load_env_state(env: TransformedEnv, state: dict) -> None:
    """Put ``state`` back into ``env``: an :func:`env_state` at once; a :func:`resume_state` of a
    training env (one with a :class:`ResumePoint`) its transforms at once, the rest when the
    resumed run's collector has reset the env (:func:`continue_episode`)."""
    _load_transform_states(env, state["transforms"])
    point = resume_point(env)
    if "base" not in state:
        env.base_env.load_rng_states(state["sub_env_rngs"])
    elif point is not None:
        point.pending = state
    else:
        env.base_env.load_replay_state(state["base"])


class ResumePoint(Transform):
    """Marks a training env as resumable, and carries what a resume needs beyond the env: the
    collector whose carrier a checkpoint saves (:meth:`watch`; its last carrier is kept when it
    shuts down), and the saved state still ``pending`` until the resumed collector has reset
    the env. Passes every step and reset through unchanged."""

    def __init__(self) -> None:
        super().__init__()
        self.pending: dict | None = None
        self._watched = None
        self.last_carrier: TensorDictBase | None = None

    def watch(self, collector) -> None:
        self._watched, self.last_carrier = collector, None

    def release(self) -> None:
        """Keep the watched collector's carrier (it is deleted when the collector shuts down)."""
        if self._watched is not None:
            self.last_carrier = collector_carrier(self._watched).clone()
            self._watched = None

    def carrier(self) -> TensorDictBase | None:
        return collector_carrier(self._watched) if self._watched is not None else self.last_carrier


def resume_point(env: TransformedEnv) -> ResumePoint | None:
    return _find(env, ResumePoint)


def resume_state(env: TransformedEnv, carrier: TensorDictBase | None = None) -> dict:
    """Everything a resumed run needs to continue ``env``'s episodes where they are: the base
    env's replay record, the transforms' state and ``carrier`` (default: the watched collector's;
    none before any collector ran, and the resumed run then starts new episodes)."""
    if carrier is None:
        point = resume_point(env)
        carrier = None if point is None else point.carrier()
    return {
        "base": env.base_env.replay_state(),
        "transforms": _transform_states(env),
        "carrier": None if carrier is None else carrier.to_dict(),
    }


def continue_episode(env: TransformedEnv, carrier: TensorDictBase) -> TensorDictBase:
    """After a resumed run's collector reset ``env`` (``carrier``: its tensordict from that
    reset), put the pending :func:`resume_state` back and return the carrier the interrupted
    run's collector held. Without one, ``carrier`` itself."""
    point = resume_point(env)
    state, point.pending = point.pending, None
    if state is None or state["carrier"] is None:
        return carrier
    env.base_env.load_replay_state(state["base"])
    _load_transform_states(env, state["transforms"])
    saved = TensorDict(state["carrier"], batch_size=carrier.batch_size)
    return carrier.copy().update(saved)
