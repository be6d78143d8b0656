"""An env's random and running state, and what it takes to put a training env back exactly where
a checkpoint left it, mid-episode included.

Why: a resumed run must continue the very trajectories the interrupted run was on. A checkpoint
can fall mid-episode (a signal, an evaluation interval that is not a multiple of the episode
length), and with terminations (Gymnasium's Hopper, Walker2d, Ant...) the sub-envs of a seed
batch are never at an episode boundary together. What matters then is the physics and the task's
hidden state of every sub-env (a target drawn at reset into the model), the transforms' running
state (distractor values and noise streams, normalisers) and the collector's carrier, the
tensordict it steps from (the observation the policy sees next, the episode return so far).
(TorchRL's ``Collector.load_state_dict`` starts a fresh trajectory instead: "runtime environment
state is not generally serializable".)

:func:`resume_state` saves the three: the base env's per-sub-env replay record
(:meth:`~absmask_rl.envs.lockstep.LockstepEnv.replay_state`: each sub-env's random state before
its latest reset, its actions since, a hash of its physics), every transform's state, and the
carrier. A resumed run builds its collector (which resets the env), then :func:`continue_episode`
replays each sub-env's episode, puts the transforms' state back over what that reset changed and
hands the carrier to the collector. :func:`env_state` is the lighter state of an env between
episodes (random streams and transforms), for evaluation envs.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Transform, TransformedEnv, VecNormV2

from absmask_rl.envs.distractors import Distractors
from absmask_rl.envs.normalization import ReturnScaling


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
    point = resume_point(env)
    if "base" in state:
        _load_transform_states(env, state["transforms"])
        if point is not None:
            point.pending = state
        else:
            env.base_env.load_replay_state(state["base"])
        return
    env.base_env.load_rng_states(state["sub_env_rngs"])
    _load_transform_states(env, state["transforms"])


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
            self.last_carrier = self._watched._carrier.clone()
            self._watched = None

    def carrier(self) -> TensorDictBase | None:
        return self._watched._carrier if self._watched is not None else self.last_carrier

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict


def resume_point(env: TransformedEnv) -> ResumePoint | None:
    return next((t for t in getattr(env, "transform", ()) if isinstance(t, ResumePoint)), None)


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
    if state is None:
        return carrier
    if state["carrier"] is None:
        return carrier
    env.base_env.load_replay_state(state["base"])
    _load_transform_states(env, state["transforms"])
    saved = TensorDict(state["carrier"], batch_size=carrier.batch_size)
    return carrier.copy().update(saved)
