"""Tasks by name, on either backend: every dm_control suite task and any Gymnasium id.

``task=<domain>-<task>`` names a task of ``dm_control.suite.ALL_TASKS`` (``quadruped-run``,
``ball_in_cup-catch``), ``task=<id>`` one of the Gymnasium MuJoCo v5 tasks (``Hopper-v5``), and
``task=gym task.id=<id>`` any other registered Gymnasium id with a continuous ``Box`` action
space. :func:`presets` gives the config of each name (the run layer registers them with Hydra's
ConfigStore); the twelve tasks of the paper keep their YAML presets in ``conf/task/`` with the
released code's velocity scales. :class:`TaskSpec` is a task config as the env builders read it.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from dm_control import suite

from absmask_rl.envs.gym_ids import check_gym_id

if TYPE_CHECKING:
    from absmask_rl.envs.lockstep import LockstepEnv
from absmask_rl.envs.task_names import GENERIC_GYM, GENERIC_GYM_HINT, MUJOCO_V5, dmc_names, presets  # noqa: F401

BACKENDS = ("dmc", "gym")


@dataclass(frozen=True)
class TaskSpec:
    """A task and how its envs are made. DMC: ``domain``, ``task``, ``velocity_scale`` (the
    released code divides the ``velocity`` keys by it) and ``time_limit`` (seconds per episode;
    ``None``: the task's own). Gymnasium: ``id``, ``max_episode_steps`` (``None``: the id's
    registered ``TimeLimit``) and ``kwargs`` for ``gymnasium.make``."""

    domain: str = ""
    task: str = ""
    velocity_scale: float = 1.0
    backend: str = "dmc"
    id: str = ""
    time_limit: float | None = None
    max_episode_steps: int | None = None
    kwargs: Mapping = field(default_factory=dict)

    @classmethod
    def from_config(cls, task: Mapping) -> TaskSpec:
        """From a resolved ``task`` group (keys absent from older configs read as DMC's)."""
        return cls(
            domain=str(task.get("domain") or ""),
            task=str(task.get("task") or ""),
            velocity_scale=float(task.get("velocity_scale", 1.0)),
            backend=str(task.get("backend", "dmc")),
            id=str(task.get("id") or ""),
            time_limit=task.get("time_limit"),
            max_episode_steps=task.get("max_episode_steps"),
            kwargs=dict(task.get("kwargs") or {}),
        )

    @property
    def name(self) -> str:
        return self.id if self.backend == "gym" else f"{self.domain}-{self.task}"

    def check(self) -> None:
        """Raise ``ValueError`` (one line naming the value and the allowed ones) unless the
        task exists on its backend and can be trained here."""
        if self.backend not in BACKENDS:
            raise ValueError(f"task.backend={self.backend!r} is invalid: must be one of {BACKENDS}")
        if self.backend == "gym":
            if not self.id:
                raise ValueError(f"task.id is missing: {GENERIC_GYM_HINT}")
            check_gym_id(self.id, self.max_episode_steps, self.kwargs)
            return
        if (self.domain, self.task) not in suite.ALL_TASKS:
            close = difflib.get_close_matches(self.name, dmc_names(), n=3)
            hint = f" (closest: {', '.join(close)})" if close else ""
            raise ValueError(f"{self.name!r} is not a dm_control suite task{hint}")
        # The suite's domain modules name their default episode length; reading it loads no env.
        default = getattr(suite._DOMAINS[self.domain], "_DEFAULT_TIME_LIMIT", None)
        if self.time_limit is None and default == float("inf"):
            raise ValueError(
                f"{self.name} has no time limit (its episodes end only on success): set "
                "task.time_limit to an episode length in seconds"
            )

    def make_batch(self, seeds: Sequence[int]) -> LockstepEnv:
        """One sub-env per seed, in lockstep."""
        # Imported here: the lockstep envs import TorchRL, and a task is checked (run.py) before it.
        from absmask_rl.envs.dmc_batch import DMCBatch
        from absmask_rl.envs.gym_batch import GymBatch

        if self.backend == "gym":
            return GymBatch(self.id, seeds, self.max_episode_steps, self.kwargs)
        return DMCBatch(self.domain, self.task, seeds, self.velocity_scale, self.time_limit)
