"""The names ``task=`` takes, without building anything: every dm_control suite task
(``<domain>-<task>``), the Gymnasium MuJoCo v5 ids, and ``gym`` (any other Gymnasium id), with the
``task`` config of each (:func:`presets`, registered with Hydra's ConfigStore by the run layer).

Why a module of its own: ``run.py --help``, shell completion and the up-front check of the
command line's group choices need the names, and nothing of the envs (no TorchRL, no torch).
"""

from __future__ import annotations

from collections.abc import Sequence

from dm_control import suite

# The Gymnasium MuJoCo v5 tasks that deep-RL papers report (task=<id> names them directly).
MUJOCO_V5 = (
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Humanoid-v5",
    "HumanoidStandup-v5",
    "Swimmer-v5",
    "Reacher-v5",
    "Pusher-v5",
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
)

GENERIC_GYM = "gym"  # task=gym task.id=<id>
GENERIC_GYM_HINT = (
    "task=gym needs task.id=<a Gymnasium id with a continuous Box action space>, e.g. Pendulum-v1"
)


def dmc_names() -> list[str]:
    """``<domain>-<task>`` of every task in ``dm_control.suite.ALL_TASKS``."""
    return [f"{domain}-{task}" for domain, task in suite.ALL_TASKS]


def presets(skip: Sequence[str] = ()) -> dict[str, dict]:
    """The ``task`` config of every name (but ``skip``: the names with a YAML preset)."""
    out: dict[str, dict] = {}
    for domain, task in suite.ALL_TASKS:
        name = f"{domain}-{task}"
        out[name] = {
            "name": name,
            "backend": "dmc",
            "domain": domain,
            "task": task,
            "velocity_scale": 1.0,
            "time_limit": None,
        }
    gym = {"backend": "gym", "velocity_scale": 1.0, "max_episode_steps": None, "kwargs": {}}
    for env_id in MUJOCO_V5:
        out[env_id] = {"name": env_id, "id": env_id, **gym}
    out[GENERIC_GYM] = {"name": "${.id}", "id": "???", **gym}
    return {k: v for k, v in out.items() if k not in set(skip)}
