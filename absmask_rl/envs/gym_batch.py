"""The Gymnasium backend of :class:`~absmask_rl.envs.lockstep.LockstepEnv`: any registered
Gymnasium id with a continuous ``Box`` action space, the MuJoCo v5 tasks first among them.

Each sub-env is ``gymnasium.make(id)`` (its ``TimeLimit`` included: reaching it is
``truncated``; an unhealthy Hopper, Walker2d, Ant or Humanoid is ``terminated``), without the
passive env checker (it checks the first steps only, and costs on every one). Sub-env ``i``'s
``np_random`` is seeded with ``seeds[i]`` as ``reset(seed=seeds[i])`` would seed it, and every
reset after that draws from it: its state before a reset is then all a resume needs.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np
from gymnasium.spaces import Box
from gymnasium.utils import seeding

from absmask_rl.envs.gym_ids import check_gym_id, make_gym  # noqa: F401 (check_gym_id re-exported)
from absmask_rl.envs.gym_labels import gym_labels
from absmask_rl.envs.lockstep import LockstepEnv, integration_hash
from absmask_rl.envs.task_names import MUJOCO_V5  # noqa: F401 (re-exported)


class GymSubEnv:
    """One Gymnasium env, stepped as a :class:`~absmask_rl.envs.lockstep.SubEnv`."""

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
        state = self.unwrapped.np_random.bit_generator.state
        return {
            "bit_generator": state["bit_generator"],
            "state": {k: str(v) for k, v in state["state"].items()},
            "has_uint32": int(state["has_uint32"]),
            "uinteger": int(state["uinteger"]),
        }

    def load_rng_state(self, state: dict) -> None:
        generator = self.unwrapped.np_random.bit_generator
        generator.state = {
            "bit_generator": state["bit_generator"],
            "state": {k: int(v) for k, v in state["state"].items()},
            "has_uint32": state["has_uint32"],
            "uinteger": state["uinteger"],
        }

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
        if not seeds:
            raise ValueError("GymBatch needs at least one seed (one per sub-env)")
        sub_envs = [GymSubEnv(env_id, s, max_episode_steps, kwargs) for s in seeds]
        super().__init__(sub_envs)
        self.seeds, self.env_id = seeds, env_id

    def __repr__(self) -> str:
        return f"{type(self).__name__}(env_id={self.env_id!r}, num_envs={self.num_envs})"
