"""An env's random and running state, and a transform that records it right before every reset.

Why: a checkpoint taken at an episode boundary must let a resumed run continue exactly. The
collector resets an env as soon as its episode ends, before the loop sees the batch, and a
resumed run's new collector resets it again; so the state to restore is the one *before* that
reset (each sub-env's task random state, the distractors' noise generators, PPO's running
normalisers), and the resumed reset then draws the very initial state the uninterrupted run
drew. :class:`ResetSnapshot`, the first transform of a training env, keeps that state;
:func:`env_state` reads the current one.
"""

from __future__ import annotations

import weakref

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform, TransformedEnv, VecNormV2

from absmask_rl.envs.distractors import Distractors
from absmask_rl.envs.normalization import ReturnScaling


def env_state(env: TransformedEnv) -> dict:
    """Everything of ``env`` that a reset or a step changes and its seeds do not determine."""
    state: dict = {"dmc": env.base_env.rng_states(), "transforms": {}}
    for i, t in enumerate(env.transform):
        if isinstance(t, (Distractors, ReturnScaling)):
            state["transforms"][str(i)] = t.stream_state()
        elif isinstance(t, VecNormV2):
            state["transforms"][str(i)] = _clone(dict(t.state_dict()))
    return state


def _clone(x: object) -> object:
    """A copy of nested dicts of tensors (VecNorm's state has its statistics in ``_extra_state``)."""
    if isinstance(x, dict):
        return {k: _clone(v) for k, v in x.items()}
    return x.clone() if isinstance(x, torch.Tensor) else x


def load_env_state(env: TransformedEnv, state: dict) -> None:
    env.base_env.load_rng_states(state["dmc"])
    for i, t in enumerate(env.transform):
        saved = state["transforms"].get(str(i))
        if isinstance(t, (Distractors, ReturnScaling)):
            t.load_stream_state(saved)
        elif isinstance(t, VecNormV2):
            t.load_state_dict(saved)


class ResetSnapshot(Transform):
    """Records :func:`env_state` of its env right before every reset. ``latest_is_reset``: no step
    has happened since, so a checkpoint now should hold the snapshot, not the current state."""

    def __init__(self) -> None:
        super().__init__()
        self.snapshot: dict | None = None
        self.latest_is_reset = False
        self._env: weakref.ref | None = None

    def attach(self, env: TransformedEnv) -> None:
        self._env = weakref.ref(env)  # not a submodule: the env owns this transform

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if self._env is not None:
            self.snapshot = env_state(self._env())
        self.latest_is_reset = True
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self.latest_is_reset = False
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def resume_state(self) -> dict:
        """The state a resumed run should start from: before the latest reset if that was the last
        thing the env did (an episode boundary), otherwise the current one."""
        env = self._env()
        return self.snapshot if self.latest_is_reset and self.snapshot is not None else env_state(env)
