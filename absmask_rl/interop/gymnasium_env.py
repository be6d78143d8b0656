"""The distracted tasks as one Gymnasium environment, ``absmask_rl/Distracted-v0``, for agents
written outside this stack (CleanRL scripts, Stable-Baselines3, JAX agents)::

    import gymnasium
    env = gymnasium.make("absmask_rl:absmask_rl/Distracted-v0", task="cheetah-run",
                         distractors="random_walk", n_controllable=20, n_uncontrollable=20)
    obs, info = env.reset(seed=0)  # seed 0 of run.py: the same observations

``env.unwrapped.labels`` names every input as a run's ``env.input_labels`` does and
``env.unwrapped.relevant_mask`` marks the task's own, so the gate AUROC of any method can be
computed against them.

**Why not a wrapper of the stack's env.** :func:`absmask_rl.envs.env.make_env` is a TorchRL
``TransformedEnv``: every step builds TensorDicts and runs each transform's ``_step`` through
TorchRL's ``EnvBase.step`` bookkeeping, about ten times the physics' own cost for a single
cheetah (``bench/bench_gymnasium_env.py``). This env drives the same pieces directly for one
sub-env: the task's :class:`~absmask_rl.envs.lockstep.SubEnv` (``DMCSubEnv`` / ``GymSubEnv``, as
the lockstep batch steps it), the family's :class:`~absmask_rl.envs.distractors.kinds.Kind`
objects held by a :class:`~absmask_rl.envs.distractors.transform.Distractors` transform (its
kinds' ``reset``, ``step`` and ``observe``, without the TensorDict plumbing around them), the
:class:`~absmask_rl.envs.distractors.transform.Projection` and the
:class:`~absmask_rl.envs.distractors.transform.RewardCoupling`. The tests compare it with ``make_env``
step by step.

Importing it imports TorchRL, which sets ``multiprocessing``'s start method to ``spawn``: an
``AsyncVectorEnv``'s workers then start fresh interpreters (guard the script with ``if __name__
== "__main__":``, or pass ``vector_kwargs={"context": "fork"}`` to ``make_vec``).
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from absmask_rl.envs.distractors.family import distractor_family
from absmask_rl.envs.distractors.transform import (
    Distractors,
    Projection,
    RewardCoupling,
    input_labels,
    label_group,
)
from absmask_rl.envs.env import family_transforms, sub_env_seeds
from absmask_rl.envs.lockstep import DMCSubEnv, GymSubEnv
from absmask_rl.envs.tasks import TaskSpec, task_spec
from absmask_rl.run.jobs import PluginError, load_plugins
from absmask_rl.run.seeding import derive_seeds

ROLES = ("train", "eval")


class DistractedEnv(gymnasium.Env):
    """A task of ``run.py`` (``task=``) with a distractor family appended to its observation
    (``distractors=``), one experiment seed at a time.

    ``task``: a dm_control ``<domain>-<task>`` name, a Gymnasium MuJoCo v5 id or any registered
    Gymnasium id with a continuous ``Box`` action space (``conf/task/`` presets keep their
    velocity scales). ``distractors``: a ``conf/distractors/`` preset; its counts, its kinds'
    options and the kinds themselves are keyword arguments overriding the preset
    (``n_controllable=20``, ``sigma=0.2``, ``uncontrollable="my_pkg.lorenz.Lorenz"`` or a name a
    plugin registers), by the same rules as ``run.py``'s ``distractors.*`` keys; ``plugins``:
    modules imported first, as ``run.py``'s ``plugins=[...]``.
    ``role``: ``"train"`` or ``"eval"``, which of a run's two envs this is. ``time_limit``: a
    dm_control task's episode length in seconds, as ``task.time_limit`` (``gymnasium.make``'s own
    ``max_episode_steps`` adds Gymnasium's ``TimeLimit`` wrapper, on either backend).
    ``render_mode="rgb_array"``: ``render()`` gives the task's frame, ``height`` x ``width``
    (default the task's own: 240 x 320 for dm_control, 480 x 480 for Gymnasium MuJoCo) from
    ``camera_id`` (dm_control; 0 as the stack's videos; Gymnasium tasks use their default camera).
    A value ``run.py`` refuses is refused here, before anything is built, with the same one-line
    ``ValueError`` (:func:`~absmask_rl.envs.distractors.family.check_distractors`: ordered ranges,
    finite numbers, counts that fit in memory).

    **Seeds.** ``reset(seed=s)`` starts experiment ``s`` as ``run.py seed=s`` does, from
    :func:`~absmask_rl.run.seeding.derive_seeds` ``(s)``: role ``train`` seeds the task with
    ``train_env`` and draws the distractor parameters from the ``train_distractors`` stream and
    their noise from ``train_noise``; role ``eval`` uses ``eval_env``, ``eval_distractors`` and
    ``eval_noise`` (a run's evaluation env with ``eval.episodes=1`` before the evaluator
    re-draws). Both draw from ``world`` what a seed's two envs share (the ``projection``
    matrix, the ``marginal`` kind's recorded task inputs). The parameters are drawn once per
    experiment, as in the paper: ``reset()`` without a seed starts the next episode of the same
    experiment (the task and the noise streams continue), as the stack's env does after an
    episode ends. A first ``reset()`` without any seed draws the experiment seed from
    Gymnasium's ``np_random`` (``experiment_seed`` says which). ``make_vec(..., num_envs=K)`` with
    ``reset(seed=s)`` runs experiments ``s, ..., s + K - 1``, a seed batch's seeds.

    **Steps.** The action space is the task's bounds in float32, the stack's action spec: the
    physics gets the float32 action as float64, the controllable distractors the float32 one,
    unclipped, as in a SAC or TD3 run. ``terminated`` and ``truncated`` are the task's (dm_control:
    its time limit truncates, a terminal state with discount 0 terminates; Gymnasium: its own
    flags). The reward is the stack's float32 reward; with a ``reward_coupling`` family it is the
    coupled one and ``info["task_reward"]`` the task's own. Step after an episode ends only
    through ``reset()``, as Gymnasium asks (a vector env's autoreset does).

    Attributes: ``labels`` (the run's ``env.input_labels``; ``mixed[i]`` under a projection),
    ``source_labels`` (before any projection), ``relevant_mask`` (``labels`` of the task's own
    inputs; all ``False`` under a projection, where no input is one), ``task_spec``, ``family``,
    ``n_controllable``, ``n_uncontrollable``, ``role``, ``experiment_seed``,
    ``distractor_parameters`` (the experiment's, as numpy arrays), ``max_episode_steps``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        task: str = "cheetah-run",
        distractors: str = "paper",
        plugins: Sequence[str] = (),
        role: str = "train",
        render_mode: str | None = None,
        time_limit: float | None = None,
        width: int | None = None,
        height: int | None = None,
        camera_id: int = 0,
        **options: Any,
    ) -> None:
        if role not in ROLES:
            raise ValueError(f"role={role!r} is invalid: must be one of {ROLES}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = self.metadata["render_modes"]
            raise ValueError(f"render_mode={render_mode!r} is invalid: must be None or one of {modes}")
        try:
            load_plugins(plugins)  # what they register is chosen by name, as in run.py
        except PluginError as e:
            raise ValueError(str(e)) from None
        try:
            family, n_con, n_unc = distractor_family(distractors, options)
        except ValueError as e:
            if "has no option" not in str(e):
                raise
            own = list(inspect.signature(DistractedEnv).parameters)[:-1]  # its keywords but **options
            raise ValueError(f"{e} (and the env's own: {own})") from None
        self.task_spec: TaskSpec = task_spec(task, time_limit)
        self.family, self.n_controllable, self.n_uncontrollable = family, n_con, n_unc
        self.role, self.render_mode, self.camera_id = role, render_mode, int(camera_id)

        self._sub = self._make_sub_env(0)
        self._row = np.zeros(len(self._sub.labels), dtype=np.float64)
        scale = np.where(self._sub.velocity, 1.0 / self.task_spec.velocity_scale, 1.0)
        self._scale = None if np.all(scale == 1.0) else scale
        self._action_shape = self._sub.action_low.shape
        self._action_dim = int(self._action_shape[0])
        kinds = family.kinds(n_con, n_unc, self._action_dim, len(self._row))
        self.source_labels: list[str] = input_labels(self._sub.labels, kinds)
        dim = len(self.source_labels)
        self.labels = [f"mixed[{i}]" for i in range(dim)] if family.projection else list(self.source_labels)
        self.relevant_mask = np.array([label_group(label) == "relevant" for label in self.labels], dtype=bool)
        self.max_episode_steps = int(self._sub.max_episode_steps)

        self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.action_space = spaces.Box(
            self._sub.action_low.astype(np.float32),
            self._sub.action_high.astype(np.float32),
            dtype=np.float32,
        )
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self._sub.control_timestep))}
        default = (240, 320) if self.task_spec.backend == "dmc" else (480, 480)
        unwrapped = getattr(self._sub, "unwrapped", None)
        default = (getattr(unwrapped, "height", default[0]), getattr(unwrapped, "width", default[1]))
        self.height = int(height or default[0])
        self.width = int(width or default[1])

        self.experiment_seed: int | None = None
        self._distractors: Distractors | None = None
        self._projection: Projection | None = None
        self._coupling: RewardCoupling | None = None

    def _make_sub_env(self, seed: int):
        t = self.task_spec
        if t.backend == "gym":
            return GymSubEnv(t.id, seed, t.max_episode_steps, t.kwargs)
        return DMCSubEnv(t.domain, t.task, seed, t.time_limit)

    def _start_experiment(self, seed: int) -> None:
        """What ``make_env`` does for one seed, in its order: seed the task and reset it once (the
        reset at the construction of TorchRL's seeded env), bind and draw the kinds, the
        projection."""
        self._close_experiment()
        seeds = derive_seeds(seed)
        parameters = seeds.generator(f"{self.role}_distractors")
        noise = seeds.generator(f"{self.role}_noise")
        world = seeds.generator("world")
        (env_seed,) = sub_env_seeds([getattr(seeds, f"{self.role}_env")], 1)
        self._sub.seed(env_seed)
        self._sub.reset(self._row)
        family = self.family
        kinds = family.kinds(self.n_controllable, self.n_uncontrollable, self._action_dim, len(self._row))
        self._distractors, self._projection, self._coupling = family_transforms(
            family, kinds, self.task_spec, [parameters], [noise], [world], 1
        )
        self.experiment_seed = int(seed)

    @property
    def distractor_parameters(self) -> dict[str, np.ndarray]:
        """The experiment's distractor parameters (the kinds' ``draw``), empty before a reset."""
        if self._distractors is None:
            return {}
        return {k: v.numpy().copy() for k, v in self._distractors.parameters_[0].items()}

    def _relevant(self) -> np.ndarray:
        """The task's observation as the lockstep env gives it: float32, velocities scaled."""
        row = self._row if self._scale is None else self._row * self._scale
        return row.astype(np.float32)

    def _observe(self, relevant: np.ndarray) -> np.ndarray:
        """``(x_rel, each kind's inputs)`` (the transform's own observation), then mixed by the
        projection; a new array each call (Gymnasium's ``check_env`` asks so)."""
        obs = self._distractors.observation(torch.from_numpy(relevant).reshape(1, -1))
        if self._projection is not None:
            obs = self._projection.mix(obs)
        return obs.numpy().reshape(-1)

    @torch.inference_mode()  # no autograd bookkeeping: ~10 % of a distracted cheetah's step
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """``seed``: start experiment ``seed`` (``run.py seed=<seed>``'s parameters and streams);
        ``None``: the next episode of the current one. ``super().reset`` seeds Gymnasium's
        ``np_random`` as ``check_env`` expects; ``options`` are not used."""
        super().reset(seed=seed)
        if seed is not None or self._distractors is None:
            self._start_experiment(seed if seed is not None else int(self.np_random.integers(2**31 - 1)))
        self._sub.reset(self._row)
        relevant = self._relevant()
        self._distractors.reset_states(torch.from_numpy(relevant).reshape(1, -1))
        return self._observe(relevant), {}

    @torch.inference_mode()
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One task step, then each kind's step on the same (float32) action, as the stack's
        env's ``Distractors`` transform does."""
        d = self._distractors
        if d is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        action = np.array(action, dtype=np.float32)  # a copy the kinds may read as a tensor
        if action.shape != self._action_shape:
            raise ValueError(f"action of shape {action.shape} is invalid: the task's is {self._action_shape}")
        reward, terminated, truncated = self._sub.step(action.astype(np.float64), self._row)
        relevant = self._relevant()
        d.step_states(torch.from_numpy(action).reshape(1, -1), torch.from_numpy(relevant).reshape(1, -1))
        obs = self._observe(relevant)
        reward = float(np.float32(reward))  # the stack's float32 reward
        if self._coupling is None:
            return obs, reward, terminated, truncated, {}
        coupled = float(self._coupling.coupled(torch.tensor([[reward]], dtype=torch.float32)))
        return obs, coupled, terminated, truncated, {"task_reward": reward}

    def render(self) -> np.ndarray | None:
        """The task's current frame, ``[height, width, 3]`` uint8 (``None`` without a render mode)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without render_mode: make the env with render_mode='rgb_array'")
            return None
        return self._sub.render(self.height, self.width, self.camera_id)

    def _close_experiment(self) -> None:
        for kind in self._distractors.kinds if self._distractors is not None else ():
            tv = getattr(kind, "tv", None)
            if tv is not None:
                tv.close()
        self._distractors = self._projection = self._coupling = None

    def close(self) -> None:
        if getattr(self, "_sub", None) is None:
            return
        self._close_experiment()
        self._sub.close()
        self._sub = None
