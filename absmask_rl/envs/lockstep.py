"""K MuJoCo sub-envs of one task, stepped in lockstep as one lean TorchRL env, for any backend.

Why not TorchRL's ``SerialEnv`` of ``DMControlEnv`` / ``GymEnv``: it pays TorchRL's per-step
bookkeeping (TensorDict construction, spec look-ups, done completion, transforms) once per
*sub-env*; a 50-env evaluation costs about 7x its raw physics time. :class:`LockstepEnv` steps the
K sub-envs in one plain Python loop over preallocated numpy buffers and builds one TensorDict for
the whole batch, so TorchRL's overhead is paid once per batched step.

A backend is a :class:`SubEnv`: one dm_control env (:class:`DMCSubEnv`) or one Gymnasium env
(:class:`GymSubEnv`). Either way the agent sees one float32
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

**The backends.** dm_control (:class:`DMCBatch`): the agent sees what the project's single-env
pipeline produces (``DMControlEnv -> ObservationNorm`` on the velocity keys ``-> DoubleToFloat ->
CatTensors``): one float32 ``observation`` vector that concatenates DMC's observation dict in its
own order, velocities divided by ``velocity_scale``. An entry of more than one dimension
(manipulator's ``arm_pos``, 8 x 2) is flattened row-major, as dm_control's own
``flatten_observation`` does, and its elements are labelled by their flat index. Gymnasium
(:class:`GymBatch`): any registered id with a continuous ``Box`` action space, the MuJoCo v5 tasks
first among them. Each sub-env is ``gymnasium.make(id)`` (its ``TimeLimit`` included: reaching it
is ``truncated``; an unhealthy Hopper, Walker2d, Ant or Humanoid is ``terminated``), without the
passive env checker. Sub-env ``i``'s ``np_random`` is seeded with ``seeds[i]`` as
``reset(seed=seeds[i])`` would seed it, and every reset after that draws from it: its state before
a reset is then all a resume needs.

**Gymnasium labels** (:func:`gym_labels`). Gate figures, the probe and the AUROC read an input by
its label, so a Gymnasium task's inputs get names as informative as DMC's ``relevant:<key>[i]``.
Gymnasium's v5 MuJoCo envs describe their observation in ``observation_structure`` (sizes of
``qpos``, ``qvel``, ``cinert``...); the entries are named after the model's joints, degrees of
freedom, bodies and tendons (``relevant:qpos[thigh_joint]``, ``relevant:cfrc_ext[torso.3]``). The
three v5 envs without one (Reacher, Pusher, InvertedDoublePendulum) follow their documented
observation tables. Anything else is ``relevant:observation[i]``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from typing import Protocol

import mujoco
import numpy as np
import torch
from dm_control import suite
from dm_env import StepType
from gymnasium.spaces import Box
from gymnasium.utils import seeding
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from absmask_rl.compat import tensordict_unchecked
from absmask_rl.envs.distractors.transform import OBSERVATION_KEY
from absmask_rl.envs.tasks import TaskSpec, dmc_time_limit, make_gym

_LAST = StepType.LAST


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
        self.control_timestep = float(env0.control_timestep)  # seconds of simulated time per step
        self.max_episode_steps = int(env0.max_episode_steps)  # the task's episode length (time limit)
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
        self._actions: list[list[np.ndarray]] = [[] for _ in self._all]  # each one's since its reset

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
        flags = {key: flag.clone() for key in ("done", "terminated", "truncated")}
        self.done_spec = Composite(flags, shape=shape, device=self.device)
        self._reset_envs(self._all)  # the reset a seeded TorchRL env does at construction
        self.is_closed = False

    @property
    def num_envs(self) -> int:
        return len(self._envs)

    def render(self, i: int, height: int, width: int, camera_id: int = 0) -> np.ndarray:
        """Sub-env ``i``'s current frame, ``[height, width, 3]`` uint8 (MuJoCo offscreen rendering;
        headless through EGL, see :func:`absmask_rl.envs.configure`)."""
        return self._envs[i].render(height, width, camera_id)

    def _reset_envs(self, indices: Sequence[int]) -> None:
        for i in indices:
            env = self._envs[i]
            self._reset_rng[i] = env.rng_state()
            env.reset(self._obs[i])
            self._actions[i] = []

    def _observation(self) -> torch.Tensor:
        obs = self._obs if self._scale is None else self._obs * self._scale
        return torch.from_numpy(obs.astype(np.float32))  # a copy: the buffer is rewritten in place

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().numpy().astype(np.float64)  # a copy: the replay keeps it
        partial = tensordict.get("_step", None)
        obs, reward, terminated, truncated = self._obs, self._reward, self._terminated, self._truncated
        envs = self._envs
        terminated.fill(False)
        truncated.fill(False)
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
        for i in indices:
            self._actions[i].append(action[i])
            reward[i, 0], terminated[i, 0], truncated[i, 0] = envs[i].step(action[i], obs[i])
        return self._output(terminated, truncated, reward=torch.from_numpy(reward.astype(np.float32)))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        self._reset_envs(self._all if mask is None else np.flatnonzero(mask.reshape(-1).numpy()).tolist())
        flags = np.zeros((self.num_envs, 1), dtype=bool)
        return self._output(flags, flags)

    def _output(
        self, terminated: np.ndarray, truncated: np.ndarray, **reward: torch.Tensor
    ) -> TensorDictBase:
        """The batch's observation (and ``reward``, on a step) and its done flags (copies: the
        buffers are rewritten in place)."""
        return tensordict_unchecked(
            {
                OBSERVATION_KEY: self._observation(),
                **reward,
                "done": torch.from_numpy(terminated | truncated),
                "terminated": torch.from_numpy(terminated.copy()),
                "truncated": torch.from_numpy(truncated.copy()),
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
        return {
            "rng": [dict(s) for s in self._reset_rng],
            "actions": [torch.from_numpy(np.array(a).reshape(-1, self._action_dim)) for a in self._actions],
            "physics": self.physics_hashes(),
            "mujoco": mujoco.__version__,
        }

    def load_replay_state(self, state: dict) -> None:
        """Reset every sub-env from its saved random state and re-step its actions; raise
        :class:`PhysicsMismatchError` when a sub-env's physics then differs from the saved one."""
        actions = state["actions"]
        if len(actions) != self.num_envs:
            raise ValueError(f"a replay record of {len(actions)} sub-envs for {self.num_envs}")
        self.load_rng_states(state["rng"])
        self._reset_envs(self._all)
        for i, (env, taken) in enumerate(zip(self._envs, actions, strict=True)):
            self._actions[i] = list(taken.numpy().astype(np.float64))
            for a in self._actions[i]:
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
        self.seeds = tuple(int(seed) + i for i in self._all)
        for env, s in zip(self._envs, self.seeds, strict=True):
            env.seed(s)
        self._reset_envs(self._all)

    def close(self, *, raise_if_closed: bool = True) -> None:
        for env in self.__dict__.get("_envs", ()):
            env.close()
        self.is_closed = True


def load_suite_task(domain: str, task: str, seed: int, time_limit: float | None = None):
    """``suite.load(domain, task)`` with its task RNG ``RandomState(seed)`` (and ``time_limit``
    seconds per episode instead of the task's own)."""
    kwargs: dict = {"random": np.random.RandomState(seed)}
    if time_limit is not None:
        kwargs["time_limit"] = float(time_limit)
    return suite.load(domain, task, task_kwargs=kwargs)


class DMCSubEnv:
    """One dm_control env. Its episode length is the task's time limit over its control
    timestep; a step at the limit is ``truncated``, a terminal state (discount 0) ``terminated``
    (TorchRL's ``DMControlEnv`` reads the discount the same way).

    ``labels`` name the flat observation element by element, ``relevant:<key>[i]`` with ``i`` the
    index into ``<key>`` flattened row-major (the layout of dm_control's ``flatten_observation``
    and of :func:`~absmask_rl.envs.distractors.transform.relevant_labels`); ``velocity`` flags the elements
    of keys whose name contains ``velocity``."""

    def __init__(self, domain: str, task: str, seed: int, time_limit: float | None = None) -> None:
        self.env = load_suite_task(domain, task, seed, time_limit)
        spec = self.env.observation_spec()
        self._slices, self.labels, start = [], [], 0
        for key, array_spec in spec.items():
            size = max(1, int(np.prod(array_spec.shape)))
            self._slices.append((key, slice(start, start + size)))
            self.labels += [f"relevant:{key}[{i}]" for i in range(size)]
            start += size
        self.observation_keys = list(spec)
        self.velocity = np.array(["velocity" in label.split("[")[0] for label in self.labels])
        action = self.env.action_spec()
        self.action_low = np.broadcast_to(action.minimum, action.shape).astype(np.float64)
        self.action_high = np.broadcast_to(action.maximum, action.shape).astype(np.float64)
        self.control_timestep = float(self.env.control_timestep())
        seconds = dmc_time_limit(domain, task) if time_limit is None else float(time_limit)
        limit = seconds / self.control_timestep  # as dm_control's Environment counts its steps
        if not math.isfinite(limit):
            raise ValueError(
                f"{domain}-{task} has no time limit (its episodes end only on success): set "
                "task.time_limit to an episode length in seconds"
            )
        self.max_episode_steps = int(round(limit))

    def seed(self, seed: int) -> None:
        self.env.task.random.seed(seed)  # in place: as a fresh RandomState(seed)

    def _write(self, observation: dict, row: np.ndarray) -> None:
        for key, sl in self._slices:
            row[sl] = np.ravel(observation[key])  # C order; a 2-D entry would not broadcast

    def reset(self, row: np.ndarray) -> None:
        self._write(self.env.reset().observation, row)

    def step(self, action: np.ndarray, row: np.ndarray) -> tuple[float, bool, bool]:
        ts = self.env.step(action)
        self._write(ts.observation, row)
        reward = ts.reward or 0.0  # None on the FIRST step of a dm_control auto-restart
        if ts.step_type is _LAST:
            # TorchRL's DMControlEnv: discount 1 at the end = time limit, else a terminal state.
            truncated = bool(np.isclose(ts.discount, 1.0))
            return reward, not truncated, truncated
        return reward, False, False

    def rng_state(self) -> dict:
        _, keys, pos, has_gauss, gauss = self.env.task.random.get_state()
        return {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        }

    def load_rng_state(self, state: dict) -> None:
        self.env.task.random.set_state(
            (
                "MT19937",
                state["keys"].numpy().astype(np.uint32),
                state["pos"],
                state["has_gauss"],
                state["gauss"],
            )
        )

    def state_hash(self, row: np.ndarray) -> str:
        return integration_hash(self.env.physics.model.ptr, self.env.physics.data.ptr)

    def render(self, height: int, width: int, camera_id: int) -> np.ndarray:
        return self.env.physics.render(height, width, camera_id=camera_id)

    def close(self) -> None:
        self.env.close()


class DMCBatch(LockstepEnv):
    """dm_control envs of one task, one per seed (``batch_size = [len(seeds)]``).

    Sub-env ``i`` is ``suite.load(domain, task)`` with its task RNG ``RandomState(seeds[i])`` and is
    reset once at construction, exactly as ``DMControlEnv(domain, task).set_seed(seeds[i])`` does,
    so the observations after ``reset()`` match that pipeline's sub-env by sub-env.

    ``dmc_observation_keys`` are DMC's observation keys in concatenation order (``observation_keys``
    is EnvBase's own property, ``["observation"]``, and is used by TorchRL itself);
    ``relevant_labels`` names every observation dimension ``relevant:<key>[i]``.
    """

    def __init__(
        self,
        domain: str,
        task: str,
        seeds: Sequence[int],
        velocity_scale: float = 1.0,
        time_limit: float | None = None,
    ) -> None:
        seeds = tuple(int(s) for s in seeds)
        sub_envs = [DMCSubEnv(domain, task, s, time_limit) for s in seeds]
        super().__init__(sub_envs, velocity_scale)
        self.seeds, self.domain, self.task_name = seeds, domain, task
        self.dmc_observation_keys: list[str] = sub_envs[0].observation_keys

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(domain={self.domain!r}, task={self.task_name!r}, "
            f"num_envs={self.num_envs}, velocity_scale={self.velocity_scale})"
        )


# (key, names from, first, size): the observation tables of Gymnasium's docs for v5.
_DOCUMENTED = {
    "Reacher": [
        ("cos_qpos", "joint", 0, 2),
        ("sin_qpos", "joint", 0, 2),
        ("qpos", "joint", 2, 2),
        ("qvel", "dof", 0, 2),
        ("fingertip_minus_target", "xyz", 0, 2),
    ],
    "Pusher": [
        ("qpos", "joint", 0, 7),
        ("qvel", "dof", 0, 7),
        ("tips_arm", "xyz", 0, 3),
        ("object", "xyz", 0, 3),
        ("goal", "xyz", 0, 3),
    ],
    "InvertedDoublePendulum": [
        ("qpos", "joint", 0, 1),
        ("sin_qpos", "joint", 1, 2),
        ("cos_qpos", "joint", 1, 2),
        ("qvel", "dof", 0, 3),
        ("qfrc_constraint", "dof", 0, 1),
    ],
}
_BODY_COMPONENTS = {"cinert": 10, "cvel": 6, "cfrc_ext": 6}


def _names(model: mujoco.MjModel, kind: int, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, kind, i) or str(i) for i in range(count)]


def _per_coordinate(model: mujoco.MjModel, address: np.ndarray, total: int) -> list[str]:
    """One name per qpos (``address = jnt_qposadr``) or dof entry: the joint's, ``.c`` for
    joints with several coordinates (a free joint's 7 positions, 6 velocities)."""
    joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    ends = [*address[1:], total]
    out = []
    for name, start, end in zip(joints, address, ends, strict=True):
        out += [name] if end - start == 1 else [f"{name}.{c}" for c in range(end - start)]
    return out


def _entries(model: mujoco.MjModel, source: str, first: int, size: int) -> list[str] | None:
    if source == "joint":
        names = _per_coordinate(model, model.jnt_qposadr, model.nq)
    elif source == "dof":
        names = _per_coordinate(model, model.jnt_dofadr, model.nv)
    elif source == "xyz":
        names = ["x", "y", "z"]
    elif source in _BODY_COMPONENTS:
        c = _BODY_COMPONENTS[source]
        bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)[1:]  # not the world body
        names = [f"{b}.{i}" for b in bodies for i in range(c)]
    elif source == "tendon":
        names = _names(model, mujoco.mjtObj.mjOBJ_TENDON, model.ntendon)
    else:
        return None
    picked = names[first : first + size]
    return picked if len(picked) == size else None


def _structured(structure: dict[str, int], model: mujoco.MjModel) -> list[tuple[str, str, int, int]]:
    """``observation_structure`` as (key, names from, first, size)."""
    skipped = int(structure.get("skipped_qpos", 0))
    parts = []
    for key, size in structure.items():
        size = int(size)
        if key == "skipped_qpos" or size == 0:
            continue
        if key == "qpos":
            parts.append((key, "joint", skipped, size))
        elif key in ("qvel", "qfrc_actuator"):
            parts.append((key, "dof", model.nv - size, size))  # the last ``size`` dofs
        elif key in _BODY_COMPONENTS:
            parts.append((key, key, 0, size))
        elif key.startswith("ten_"):
            parts.append((key, "tendon", 0, size))
        else:
            parts.append((key, "index", 0, size))
    return parts


def gym_labels(env_id: str, unwrapped: object, obs_dim: int) -> list[str]:
    """``obs_dim`` labels for the Gymnasium env ``env_id`` (``unwrapped``: its unwrapped env)."""
    model = getattr(unwrapped, "model", None)
    structure = getattr(unwrapped, "observation_structure", None)
    base = env_id.split(":")[-1].split("-v")[0]
    if model is None:
        parts = None
    elif structure is not None:
        parts = _structured(structure, model)
    else:
        parts = _DOCUMENTED.get(base)
    labels: list[str] = []
    for key, source, first, size in parts or ():
        names = _entries(model, source, first, size) or [str(i) for i in range(size)]
        labels += [f"relevant:{key}[{n}]" for n in names]
    if len(labels) != obs_dim or len(set(labels)) != obs_dim:
        return [f"relevant:observation[{i}]" for i in range(obs_dim)]
    return labels


class GymSubEnv:
    """One Gymnasium env, stepped as a :class:`SubEnv`."""

    def __init__(
        self, env_id: str, seed: int, max_episode_steps: int | None = None, kwargs: Mapping | None = None
    ) -> None:
        self.env = make_gym(env_id, max_episode_steps, kwargs)
        self.unwrapped = self.env.unwrapped
        space = self.env.action_space
        if not isinstance(space, Box) or len(space.shape) != 1:
            raise ValueError(f"task.id={env_id!r} has the action space {space}, not a continuous Box")
        self.action_low = np.asarray(space.low, dtype=np.float64)
        self.action_high = np.asarray(space.high, dtype=np.float64)
        self.seed(seed)
        obs_dim = int(np.prod(self.env.observation_space.shape))
        self.labels = gym_labels(env_id, self.unwrapped, obs_dim)
        self.velocity = np.zeros(obs_dim, dtype=bool)  # no velocity scaling on Gymnasium tasks
        self.control_timestep = float(getattr(self.unwrapped, "dt", 1.0))
        self.max_episode_steps = int(self.env.spec.max_episode_steps)
        self._mujoco = isinstance(getattr(self.unwrapped, "model", None), mujoco.MjModel)
        self._ended = False
        self._renderer: mujoco.Renderer | None = None

    def seed(self, seed: int) -> None:
        self.unwrapped.np_random = seeding.np_random(int(seed))[0]

    def reset(self, row: np.ndarray) -> None:
        obs, _ = self.env.reset()
        row[:] = np.ravel(obs)
        self._ended = False

    def step(self, action: np.ndarray, row: np.ndarray) -> tuple[float, bool, bool]:
        if self._ended:  # a new episode, as dm_control starts one when stepped after its end
            self.reset(row)
            return 0.0, False, False
        obs, reward, terminated, truncated, _ = self.env.step(action)
        row[:] = np.ravel(obs)
        self._ended = bool(terminated or truncated)
        return float(reward), bool(terminated), bool(truncated) and not terminated

    def rng_state(self) -> dict:
        """``np_random``'s bit-generator state, its 128-bit integers as strings (so the state
        loads with ``torch.load(weights_only=True)``)."""
        state = self.unwrapped.np_random.bit_generator.state  # PCG64's, as seed() makes it
        return {**state, "state": {k: str(v) for k, v in state["state"].items()}}

    def load_rng_state(self, state: dict) -> None:
        generator = self.unwrapped.np_random.bit_generator
        generator.state = {**state, "state": {k: int(v) for k, v in state["state"].items()}}

    def state_hash(self, row: np.ndarray) -> str:
        if self._mujoco:
            return integration_hash(self.unwrapped.model, self.unwrapped.data)
        return hashlib.sha256(row.tobytes()).hexdigest()  # not MuJoCo: the observation

    def render(self, height: int, width: int, camera_id: int) -> np.ndarray:
        """A frame from the env's own default camera (``default_camera_config`` of Gymnasium's
        MuJoCo envs), through MuJoCo's offscreen renderer."""
        if not self._mujoco:
            raise NotImplementedError("videos of Gymnasium tasks need a MuJoCo env")
        model, data = self.unwrapped.model, self.unwrapped.data
        if self._renderer is None or (self._renderer.height, self._renderer.width) != (height, width):
            self._renderer = mujoco.Renderer(model, height, width)
        camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, camera)
        config = getattr(getattr(self.unwrapped, "mujoco_renderer", None), "default_cam_config", None) or {}
        for key, value in config.items():
            if key == "trackbodyid":
                camera.type, camera.trackbodyid = mujoco.mjtCamera.mjCAMERA_TRACKING, int(value)
            elif key == "lookat":
                camera.lookat[:] = value
            elif hasattr(camera, key):
                setattr(camera, key, value)
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self.env.close()


class GymBatch(LockstepEnv):
    """Gymnasium envs of one id, one per seed (``batch_size = [len(seeds)]``)."""

    def __init__(
        self,
        env_id: str,
        seeds: Sequence[int],
        max_episode_steps: int | None = None,
        kwargs: Mapping | None = None,
    ) -> None:
        seeds = tuple(int(s) for s in seeds)
        sub_envs = [GymSubEnv(env_id, s, max_episode_steps, kwargs) for s in seeds]
        super().__init__(sub_envs)
        self.seeds, self.env_id = seeds, env_id

    def __repr__(self) -> str:
        return f"{type(self).__name__}(env_id={self.env_id!r}, num_envs={self.num_envs})"


def make_batch(task: TaskSpec, seeds: Sequence[int]) -> LockstepEnv:
    """``task``'s envs, one sub-env per seed, in lockstep."""
    if task.backend == "gym":
        return GymBatch(task.id, seeds, task.max_episode_steps, task.kwargs)
    return DMCBatch(task.domain, task.task, seeds, task.velocity_scale, task.time_limit)
