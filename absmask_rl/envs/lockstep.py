"""K MuJoCo sub-envs of one task, stepped in lockstep as one lean TorchRL env, for any backend.

Why not TorchRL's ``SerialEnv`` of ``DMControlEnv`` / ``GymEnv``: it pays TorchRL's per-step
bookkeeping (TensorDict construction, spec look-ups, done completion, transforms) once per
*sub-env*; a 50-env evaluation costs about 7x its raw physics time. :class:`LockstepEnv` steps the
K sub-envs in one plain Python loop over preallocated numpy buffers and builds one TensorDict for
the whole batch, so TorchRL's overhead is paid once per batched step.

A backend is a :class:`SubEnv`: one dm_control env (:mod:`absmask_rl.envs.dmc_batch`) or one
Gymnasium env (:mod:`absmask_rl.envs.gym_batch`). Either way the agent sees one float32
``observation`` vector per sub-env, velocities divided by ``velocity_scale``, and
``terminated`` and ``truncated`` apart (``done`` is their union): a terminal state must not be
bootstrapped, a time limit must.

**Exact resume.** Every sub-env keeps its own replay record: its random state right before its
latest reset and the actions it took since. :meth:`LockstepEnv.replay_state` returns it with a
hash of every sub-env's MuJoCo integration state (``mjSTATE_INTEGRATION``: time, positions,
velocities, actuator activations, warm start, controls); :meth:`LockstepEnv.load_replay_state`
resets each sub-env from its saved random state, re-steps its actions and checks the hash. The
physics and the task's hidden state (a target drawn at reset into the model) come back exactly on
the same MuJoCo build; on another build the hash differs and the load refuses
(:class:`PhysicsMismatchError`) rather than continue a different trajectory. Sub-envs reset at
different times (terminations), so each one replays only its own episode.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from absmask_rl.envs.distractors import OBSERVATION_KEY


class PhysicsMismatchError(RuntimeError):
    """A replayed sub-env's physics differs from the one the replay record was taken from."""


class SubEnv(Protocol):
    """One env of a backend, as :class:`LockstepEnv` steps it. Observations are written into a
    row of the batch's float64 buffer; ``step`` returns ``(reward, terminated, truncated)``. A
    sub-env stepped after its episode ended starts a new one (reward 0 on that step), as
    dm_control's own envs do."""

    labels: list[str]  # one ``relevant:<key>[<name>]`` per observation dimension
    velocity: np.ndarray  # bool per observation dimension: divided by ``velocity_scale``
    action_low: np.ndarray
    action_high: np.ndarray
    control_timestep: float  # seconds of simulated time per step
    max_episode_steps: int  # the task's time limit in steps

    def seed(self, seed: int) -> None: ...

    def reset(self, row: np.ndarray) -> None: ...

    def step(self, action: np.ndarray, row: np.ndarray) -> tuple[float, bool, bool]: ...

    def rng_state(self) -> dict: ...

    def load_rng_state(self, state: dict) -> None: ...

    def state_hash(self, row: np.ndarray) -> str:
        """A hash of everything the next steps depend on (:func:`integration_hash` for MuJoCo);
        ``row``: the sub-env's current observation."""

    def render(self, height: int, width: int, camera_id: int) -> np.ndarray: ...

    def close(self) -> None: ...


def integration_hash(model: mujoco.MjModel, data: mujoco.MjData) -> str:
    """SHA-256 of MuJoCo's integration state (``mj_getState`` with ``mjSTATE_INTEGRATION``)."""
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec), dtype=np.float64)
    mujoco.mj_getState(model, data, state, spec)
    return hashlib.sha256(state.tobytes()).hexdigest()


class LockstepEnv(EnvBase):
    """``sub_envs`` stepped together (``batch_size = [K]``, cpu). ``"_reset"`` resets the masked
    sub-envs only and ``"_step"`` steps the masked ones only (as ``SerialEnv``: the others keep
    their observation and done flags, with reward 0)."""

    def __init__(self, sub_envs: Sequence[SubEnv], velocity_scale: float = 1.0) -> None:
        if not sub_envs:
            raise ValueError(f"{type(self).__name__} needs at least one sub-env (one seed per sub-env)")
        if velocity_scale == 0:
            raise ValueError("velocity_scale must be non-zero")
        n = len(sub_envs)
        super().__init__(device="cpu", batch_size=torch.Size([n]))
        self._envs = list(sub_envs)
        self.velocity_scale = float(velocity_scale)
        env0 = self._envs[0]
        self.relevant_labels: list[str] = list(env0.labels)
        dim = len(self.relevant_labels)
        scale = np.where(env0.velocity, 1.0 / self.velocity_scale, 1.0)
        self._scale = None if np.all(scale == 1.0) else scale

        # Persistent per-sub-env state: each row always holds that sub-env's latest raw observation.
        self._obs = np.zeros((n, dim), dtype=np.float64)
        self._reward = np.zeros((n, 1), dtype=np.float64)
        self._terminated = np.zeros((n, 1), dtype=bool)
        self._truncated = np.zeros((n, 1), dtype=bool)
        self._all = tuple(range(n))
        self._action_dim = int(env0.action_low.shape[0])
        self._reset_rng: list[dict | None] = [None] * n
        self._log = np.zeros((64, n, self._action_dim), dtype=np.float64)
        self._log_stepped = np.zeros((64, n), dtype=bool)
        self._t = 0  # rows of the log in use
        self._start = np.zeros(n, dtype=np.int64)  # each sub-env's first log row since its reset

        low = torch.from_numpy(env0.action_low.astype(np.float32))
        high = torch.from_numpy(env0.action_high.astype(np.float32))
        shape = self.batch_size
        self.observation_spec = Composite(
            {OBSERVATION_KEY: Unbounded((n, dim), dtype=torch.float32, device=self.device)},
            shape=shape,
            device=self.device,
        )
        self.action_spec = Bounded(
            low=low.expand(n, -1).clone(),
            high=high.expand(n, -1).clone(),
            shape=(n, self._action_dim),
            dtype=torch.float32,
            device=self.device,
        )
        self.reward_spec = Unbounded((n, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, (n, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            shape=shape,
            device=self.device,
        )
        self._reset_envs(self._all)  # the reset a seeded TorchRL env does at construction
        self.is_closed = False

    @property
    def num_envs(self) -> int:
        return len(self._envs)

    @property
    def control_timestep(self) -> float:
        """Seconds of simulated time per step (the task's control timestep)."""
        return float(self._envs[0].control_timestep)

    @property
    def max_episode_steps(self) -> int:
        """The task's episode length in steps (its time limit)."""
        return int(self._envs[0].max_episode_steps)

    def render(self, i: int, height: int, width: int, camera_id: int = 0) -> np.ndarray:
        """Sub-env ``i``'s current frame, ``[height, width, 3]`` uint8 (MuJoCo offscreen rendering;
        headless through EGL, see :mod:`absmask_rl.envs.headless`)."""
        return self._envs[i].render(height, width, camera_id)

    def _reset_envs(self, indices: Sequence[int]) -> None:
        for i in indices:
            env = self._envs[i]
            self._reset_rng[i] = env.rng_state()
            env.reset(self._obs[i])
            self._start[i] = self._t

    def _observation(self) -> torch.Tensor:
        obs = self._obs if self._scale is None else self._obs * self._scale
        return torch.from_numpy(obs.astype(np.float32))  # a copy: the buffer is rewritten in place

    def _record(self, action: np.ndarray, stepped: np.ndarray | None) -> None:
        """Append one step to the replay log, dropping the rows no sub-env's episode needs."""
        if self._t == self._log.shape[0]:
            first = int(self._start.min())
            kept = self._t - first
            if kept > self._log.shape[0] // 2:  # grow: some episode is longer than half the log
                self._log = np.concatenate([self._log, np.zeros_like(self._log)])
                self._log_stepped = np.concatenate([self._log_stepped, np.zeros_like(self._log_stepped)])
            self._log[:kept] = self._log[first : self._t]
            self._log_stepped[:kept] = self._log_stepped[first : self._t]
            self._t, self._start = kept, self._start - first
        self._log[self._t] = action
        self._log_stepped[self._t] = True if stepped is None else stepped
        self._t += 1

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().numpy().astype(np.float64, copy=False)
        partial = tensordict.get("_step", None)
        obs, reward, terminated, truncated = self._obs, self._reward, self._terminated, self._truncated
        envs = self._envs
        terminated.fill(False)
        truncated.fill(False)
        stepped = None
        if partial is None:
            indices = self._all
        else:
            stepped = partial.reshape(-1).numpy()
            indices = np.flatnonzero(stepped).tolist()
            reward.fill(0.0)
            for key, flags in (("terminated", terminated), ("truncated", truncated)):
                previous = tensordict.get(key, None)
                if previous is not None:
                    flags[~stepped] = previous.reshape(flags.shape).numpy()[~stepped]
        self._record(action, stepped)
        for i in indices:
            reward[i, 0], terminated[i, 0], truncated[i, 0] = envs[i].step(action[i], obs[i])
        # _new_unsafe (as TorchRL's GymLikeEnv): these fresh tensors need none of the checks of TensorDict().
        return TensorDict._new_unsafe(
            {
                OBSERVATION_KEY: self._observation(),
                "reward": torch.from_numpy(reward.astype(np.float32)),
                "done": torch.from_numpy(terminated | truncated),
                "terminated": torch.from_numpy(terminated.copy()),
                "truncated": torch.from_numpy(truncated.copy()),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self._reset_envs(self._all)
        else:
            self._reset_envs(np.flatnonzero(mask.reshape(-1).numpy()).tolist())
        flags = torch.zeros((self.num_envs, 1), dtype=torch.bool)
        return TensorDict._new_unsafe(
            {
                OBSERVATION_KEY: self._observation(),
                "done": flags,
                "terminated": flags.clone(),
                "truncated": flags.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def rng_states(self) -> list[dict]:
        """Each sub-env's random state (what its next reset draws from), as plain tensors and
        numbers (loadable with ``torch.load(weights_only=True)``)."""
        return [env.rng_state() for env in self._envs]

    def load_rng_states(self, states: Sequence[dict]) -> None:
        if len(states) != self.num_envs:
            raise ValueError(f"{len(states)} random states for {self.num_envs} sub-envs")
        for env, state in zip(self._envs, states, strict=True):
            env.load_rng_state(state)

    def physics_hashes(self) -> list[str]:
        """Every sub-env's :meth:`SubEnv.state_hash`."""
        return [env.state_hash(self._obs[i]) for i, env in enumerate(self._envs)]

    def replay_state(self) -> dict:
        """Each sub-env's random state before its latest reset, the actions it took since
        (``[steps, action_dim]``) and :meth:`physics_hashes`: what :meth:`load_replay_state`
        needs to put the batch back where it is now."""
        actions = []
        for i in self._all:
            rows = slice(int(self._start[i]), self._t)
            taken = self._log[rows, i][self._log_stepped[rows, i]]
            actions.append(torch.from_numpy(taken.copy()))
        return {
            "rng": [dict(s) for s in self._reset_rng],
            "actions": actions,
            "physics": self.physics_hashes(),
            "mujoco": mujoco.__version__,
        }

    def load_replay_state(self, state: dict) -> None:
        """Reset every sub-env from its saved random state and re-step its actions; raise
        :class:`PhysicsMismatchError` when a sub-env's physics then differs from the saved one."""
        actions = state["actions"]
        if len(actions) != self.num_envs:
            raise ValueError(f"a replay record of {len(actions)} sub-envs for {self.num_envs}")
        length = max((len(a) for a in actions), default=0)
        capacity = max(64, 2 * length)
        self._log = np.zeros((capacity, self.num_envs, self._action_dim), dtype=np.float64)
        self._log_stepped = np.zeros((capacity, self.num_envs), dtype=bool)
        self._t = length
        for i, (env, rng, taken) in enumerate(zip(self._envs, state["rng"], actions, strict=True)):
            env.load_rng_state(rng)
            self._reset_rng[i] = env.rng_state()
            env.reset(self._obs[i])
            self._start[i] = length - len(taken)
            steps = taken.numpy().astype(np.float64)
            self._log[length - len(taken) : length, i] = steps
            self._log_stepped[length - len(taken) : length, i] = True
            for a in steps:
                env.step(a, self._obs[i])
        for i, (now, saved) in enumerate(zip(self.physics_hashes(), state["physics"], strict=True)):
            if now != saved:
                raise PhysicsMismatchError(
                    f"sub-env {i}'s physics after re-stepping its {len(actions[i])} recorded steps "
                    f"differs from the checkpoint's (written with MuJoCo {state.get('mujoco', '?')}, "
                    f"this is MuJoCo {mujoco.__version__}): the run cannot continue exactly here; "
                    "resume it where the MuJoCo build matches the one that wrote it"
                )

    def _set_seed(self, seed: int | None) -> None:
        """Sub-env ``i`` gets seed ``seed + i`` and is reset (as TorchRL's ``set_seed``)."""
        if seed is None:
            return
        seed = int(seed)
        for i, env in enumerate(self._envs):
            env.seed(seed + i)
        self.seeds = tuple(seed + i for i in self._all)
        self._reset_envs(self._all)

    def close(self, *, raise_if_closed: bool = True) -> None:
        for env in self.__dict__.get("_envs", ()):
            env.close()
        self.is_closed = True
