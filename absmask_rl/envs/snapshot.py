"""An env's random and running state, and a transform that records what it takes to put a
training env back exactly where a checkpoint left it, mid-episode included.

Why: a resumed run must continue the very trajectory the interrupted run was on. The collector
resets an env as soon as its episode ends, before the loop sees the batch, and a resumed run's
new collector resets it again; and a checkpoint can fall mid-episode (a signal, an evaluation
interval that is not a multiple of the episode length), where the physics state, the task's
hidden state (e.g. a target's position, drawn at reset into the model), the controllable
distractors' values and the episode return all matter. :class:`ResetSnapshot`, the first
transform of a training env, keeps the env's random and running state from right before the
latest reset and the actions taken since. A resume puts that state back; the new collector's
reset then draws the very initial state the interrupted run drew, and :func:`continue_episode`
re-steps the recorded actions through the whole env (physics, distractors, running normalisers,
episode return), which is exact because every step is deterministic given the restored streams.
(TorchRL's ``Collector.load_state_dict`` starts a fresh trajectory instead: "runtime environment
state is not generally serializable".) :func:`env_state` reads the current state.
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
    """Put ``state`` (:func:`env_state`, or :meth:`ResetSnapshot.resume_state`, whose actions
    then wait in the snapshot transform for :func:`continue_episode`) back into ``env``."""
    env.base_env.load_rng_states(state["dmc"])
    for i, t in enumerate(env.transform):
        saved = state["transforms"].get(str(i))
        if isinstance(t, (Distractors, ReturnScaling)):
            t.load_stream_state(saved)
        elif isinstance(t, VecNormV2):
            t.load_state_dict(saved)
        elif isinstance(t, ResetSnapshot):
            t.pending = state.get("actions")


class ResetSnapshot(Transform):
    """Records :func:`env_state` of its env right before every reset and the actions of every step
    since (``[steps, N, action_dim]``, in a buffer allocated once per episode length).
    ``pending``: actions a resumed run still has to re-step (:func:`continue_episode`)."""

    def __init__(self) -> None:
        super().__init__()
        self.snapshot: dict | None = None
        self.pending: torch.Tensor | None = None
        self._actions: torch.Tensor | None = None
        self._steps = 0
        self._whole_episode = False  # every sub-env was reset together at the latest reset
        self._env: weakref.ref | None = None

    def attach(self, env: TransformedEnv) -> None:
        self._env = weakref.ref(env)  # not a submodule: the env owns this transform

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if self._env is not None:
            self.snapshot = env_state(self._env())
        mask = None if tensordict is None else tensordict.get("_reset", None)
        self._whole_episode = mask is None or bool(mask.all())
        self._steps = 0
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if self._actions is None or self._steps == self._actions.shape[0]:
            grown = torch.empty((max(2 * self._steps, 64), *action.shape), dtype=action.dtype)
            if self._actions is not None:
                grown[: self._steps] = self._actions
            self._actions = grown
        self._actions[self._steps].copy_(action)
        self._steps += 1
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def resume_state(self) -> dict:
        """The state a resumed run starts from: the state before the latest reset and the actions
        since (none at an episode boundary). Without a snapshot of a reset of every sub-env
        (never at DMC's fixed-length, lockstep episodes), the current state and no actions: the
        resumed run then starts a new episode."""
        env = self._env()
        if self.snapshot is None or not self._whole_episode:
            return {**env_state(env), "actions": None}
        return {**self.snapshot, "actions": self._actions[: self._steps].clone() if self._steps else None}


def continue_episode(env: TransformedEnv, carrier: TensorDictBase) -> TensorDictBase:
    """Re-step a resumed env's recorded actions from ``carrier`` (the collector's tensordict right
    after its reset) and return the root tensordict the interrupted run's collector held: where
    the episode was when the checkpoint was taken."""
    snapshot = next(t for t in env.transform if isinstance(t, ResetSnapshot))
    actions, snapshot.pending = snapshot.pending, None
    if actions is None:
        return carrier
    current = carrier.copy()
    for action in actions:
        current.set("action", action.clone())
        _, current = env.step_and_maybe_reset(current)
    return current
