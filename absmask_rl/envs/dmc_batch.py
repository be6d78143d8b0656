"""A batch of DeepMind Control Suite envs of one task as one lean TorchRL env.

TorchRL's ``SerialEnv`` of N ``DMControlEnv`` pays TorchRL's per-step bookkeeping (TensorDict
construction, spec look-ups, done completion, transforms) once per *sub-env*: a 50-env evaluation
costs about 7x its raw physics time. :class:`DMCBatch` steps the N dm_control envs in one plain
Python loop over preallocated numpy buffers and builds one TensorDict for the whole batch, so the
TorchRL overhead is paid once per batched step and the total stays close to the physics time.

The agent sees what the project's single-env pipeline produces (``DMControlEnv -> ObservationNorm``
on the velocity keys ``-> DoubleToFloat -> CatTensors``): one float32 ``observation`` vector that
concatenates DMC's observation dict in its own order, velocities divided by ``velocity_scale``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from dm_control import suite
from dm_env import StepType
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from absmask_rl.envs.distractors import OBSERVATION_KEY

_LAST = StepType.LAST


class DMCBatch(EnvBase):
    """N independent dm_control envs of one task, stepped together (``batch_size = [N]``, cpu).

    Sub-env ``i`` is ``suite.load(domain, task)`` with its task RNG ``RandomState(seeds[i])`` and is
    reset once at construction, exactly as ``DMControlEnv(domain, task).set_seed(seeds[i])`` does,
    so the observations after ``reset()`` match that pipeline's sub-env by sub-env.

    ``dmc_observation_keys`` are DMC's observation keys in concatenation order (``observation_keys``
    is EnvBase's own property, ``["observation"]``, and is used by TorchRL itself);
    ``relevant_labels`` names every observation dimension ``relevant:<key>[i]``.

    A sub-env stepped after its episode ended is restarted by dm_control itself (reward 0 on that
    step); reset done sub-envs with ``"_reset"`` as TorchRL's rollouts and collectors do.
    """

    def __init__(self, domain: str, task: str, seeds: Sequence[int], velocity_scale: float = 1.0) -> None:
        seeds = tuple(int(s) for s in seeds)
        if not seeds:
            raise ValueError("DMCBatch needs at least one seed (one per sub-env)")
        if velocity_scale == 0:
            raise ValueError("velocity_scale must be non-zero")
        n = len(seeds)
        super().__init__(device="cpu", batch_size=torch.Size([n]))
        self.domain = domain
        self.task_name = task
        self.velocity_scale = float(velocity_scale)
        self.seeds = seeds
        self._envs = [
            suite.load(domain, task, task_kwargs={"random": np.random.RandomState(s)}) for s in seeds
        ]

        env0 = self._envs[0]
        self.dmc_observation_keys: list[str] = list(env0.observation_spec())
        slices, labels, start = [], [], 0
        for key, array_spec in env0.observation_spec().items():
            size = max(1, int(np.prod(array_spec.shape)))
            slices.append((key, slice(start, start + size)))
            labels += [f"relevant:{key}[{i}]" for i in range(size)]
            start += size
        self._slices = tuple(slices)
        self.relevant_labels: list[str] = labels
        dim = start

        scale = np.ones(dim)
        for key, sl in self._slices:
            if "velocity" in key:
                scale[sl] = 1.0 / self.velocity_scale
        self._scale = None if np.all(scale == 1.0) else scale

        # Persistent per-sub-env state: each row always holds that sub-env's latest raw observation.
        self._obs = np.zeros((n, dim), dtype=np.float64)
        self._reward = np.zeros((n, 1), dtype=np.float64)
        self._terminated = np.zeros((n, 1), dtype=bool)
        self._truncated = np.zeros((n, 1), dtype=bool)
        self._all = tuple(range(n))

        action = env0.action_spec()
        low = torch.from_numpy(np.broadcast_to(action.minimum, action.shape).astype(np.float32))
        high = torch.from_numpy(np.broadcast_to(action.maximum, action.shape).astype(np.float32))
        shape = self.batch_size
        self.observation_spec = Composite(
            {OBSERVATION_KEY: Unbounded((n, dim), dtype=torch.float32, device=self.device)},
            shape=shape,
            device=self.device,
        )
        self.action_spec = Bounded(
            low=low.expand(n, -1).clone(),
            high=high.expand(n, -1).clone(),
            shape=(n, *action.shape),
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
        self._reset_envs(self._all)  # the reset DMControlEnv.set_seed does
        self.is_closed = False

    @property
    def num_envs(self) -> int:
        return len(self._envs)

    @property
    def control_timestep(self) -> float:
        """Seconds of simulated time per step (the task's control timestep)."""
        return float(self._envs[0].control_timestep())

    def render(self, i: int, height: int, width: int, camera_id: int = 0) -> np.ndarray:
        """Sub-env ``i``'s current frame, ``[height, width, 3]`` uint8 (MuJoCo offscreen rendering;
        headless through EGL, see :mod:`absmask_rl.envs.headless`)."""
        return self._envs[i].physics.render(height, width, camera_id=camera_id)

    def _write_observation(self, i: int, observation: dict) -> None:
        row = self._obs[i]
        for key, sl in self._slices:
            row[sl] = observation[key]

    def _reset_envs(self, indices: Sequence[int]) -> None:
        for i in indices:
            self._write_observation(i, self._envs[i].reset().observation)

    def _observation(self) -> torch.Tensor:
        obs = self._obs if self._scale is None else self._obs * self._scale
        return torch.from_numpy(obs.astype(np.float32))  # a copy: the buffer is rewritten in place

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().numpy().astype(np.float64, copy=False)
        partial = tensordict.get("_step", None)
        obs, reward, terminated, truncated = self._obs, self._reward, self._terminated, self._truncated
        slices, envs = self._slices, self._envs
        terminated.fill(False)
        truncated.fill(False)
        if partial is None:
            indices = self._all
        else:
            # As SerialEnv: a sub-env left out keeps its observation and done flags, with reward 0.
            stepped = partial.reshape(-1).numpy()
            indices = np.flatnonzero(stepped).tolist()
            reward.fill(0.0)
            for key, flags in (("terminated", terminated), ("truncated", truncated)):
                previous = tensordict.get(key, None)
                if previous is not None:
                    flags[~stepped] = previous.reshape(flags.shape).numpy()[~stepped]
        for i in indices:
            ts = envs[i].step(action[i])
            row, observation = obs[i], ts.observation
            for key, sl in slices:
                row[sl] = observation[key]
            reward[i, 0] = ts.reward or 0.0  # None on the FIRST step of a dm_control auto-restart
            if ts.step_type is _LAST:
                # TorchRL's DMControlEnv: discount 1 at the end = time limit, else a terminal state.
                if np.isclose(ts.discount, 1.0):
                    truncated[i, 0] = True
                else:
                    terminated[i, 0] = True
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
        """Each sub-env's task random state (what its next reset draws from), as plain tensors
        and numbers (loadable with ``torch.load(weights_only=True)``)."""
        return [_random_state(env.task.random) for env in self._envs]

    def load_rng_states(self, states: Sequence[dict]) -> None:
        if len(states) != self.num_envs:
            raise ValueError(f"{len(states)} random states for {self.num_envs} sub-envs")
        for env, state in zip(self._envs, states, strict=True):
            env.task.random.set_state(
                (
                    "MT19937",
                    state["keys"].numpy().astype(np.uint32),
                    state["pos"],
                    state["has_gauss"],
                    state["gauss"],
                )
            )

    def _set_seed(self, seed: int | None) -> None:
        """Sub-env ``i`` gets ``RandomState(seed + i)`` and is reset (as ``DMControlEnv.set_seed``)."""
        if seed is None:
            return
        seed = int(seed)
        self.seeds = tuple(seed + i for i in self._all)
        for env, s in zip(self._envs, self.seeds, strict=True):
            env.task._random = np.random.RandomState(s)
        self._reset_envs(self._all)

    def close(self, *, raise_if_closed: bool = True) -> None:
        for env in self.__dict__.get("_envs", ()):
            env.close()
        self.is_closed = True

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(domain={self.domain!r}, task={self.task_name!r}, "
            f"num_envs={self.num_envs}, velocity_scale={self.velocity_scale})"
        )


def _random_state(random: np.random.RandomState) -> dict:
    _, keys, pos, has_gauss, gauss = random.get_state()
    return {
        "keys": torch.from_numpy(keys.astype(np.int64)),
        "pos": int(pos),
        "has_gauss": int(has_gauss),
        "gauss": float(gauss),
    }
