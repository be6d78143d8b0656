"""The DeepMind Control Suite backend of :class:`~absmask_rl.envs.lockstep.LockstepEnv`.

The agent sees what the project's single-env pipeline produces (``DMControlEnv -> ObservationNorm``
on the velocity keys ``-> DoubleToFloat -> CatTensors``): one float32 ``observation`` vector that
concatenates DMC's observation dict in its own order, velocities divided by ``velocity_scale``.
An entry of more than one dimension (manipulator's ``arm_pos``, 8 x 2) is flattened row-major, as
dm_control's own ``flatten_observation`` does, and its elements are labelled by their flat index.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from dm_control import suite
from dm_env import StepType

from absmask_rl.envs.lockstep import LockstepEnv, integration_hash

_LAST = StepType.LAST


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
    and of :func:`~absmask_rl.envs.distractors.relevant_labels`); ``velocity`` flags the elements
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
        limit = self.env._step_limit  # dm_control's own: time_limit / control_timestep
        if not np.isfinite(limit):
            raise ValueError(
                f"{domain}-{task} has no time limit (its episodes end only on success): set "
                "task.time_limit to an episode length in seconds"
            )
        self.max_episode_steps = int(round(limit))

    def seed(self, seed: int) -> None:
        self.env.task._random = np.random.RandomState(seed)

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
        if not seeds:
            raise ValueError("DMCBatch needs at least one seed (one per sub-env)")
        sub_envs = [DMCSubEnv(domain, task, s, time_limit) for s in seeds]
        super().__init__(sub_envs, velocity_scale)
        self.seeds, self.domain, self.task_name = seeds, domain, task
        self.dmc_observation_keys: list[str] = sub_envs[0].observation_keys

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(domain={self.domain!r}, task={self.task_name!r}, "
            f"num_envs={self.num_envs}, velocity_scale={self.velocity_scale})"
        )
