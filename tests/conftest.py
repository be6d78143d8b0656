"""Shared fixtures: Hydra composition of the project's real config, tiny budgets."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import matplotlib

from absmask_rl.envs import configure

configure()  # as the entry points do, before dm_control is imported
matplotlib.use("Agg")

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

from absmask_rl.envs.tasks import register
from absmask_rl.run.config import register_schemas
from absmask_rl.run.train import flush_subnormals

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
register(CONF)  # as run.py does: every dm_control and Gymnasium MuJoCo task by name
register_schemas()  # as run.py does: the schemas the presets start from
flush_subnormals()  # as run.py and evaluate.py do before they build an agent

# A few thousand frames at most: real physics and real losses, small budgets.
TINY = [
    "total_frames=600",
    "algo.learning_starts=400",
    "algo.batch_size=32",
    "eval.interval=300",
    "eval.episodes=2",
    "eval.max_steps=100",
    "log_interval=100",
    "logger=none",
]


_initialized_dir: list[Path] = []


def compose_from(config_dir: Path, overrides: list[str] | None = None) -> DictConfig:
    """``config.yaml`` of ``config_dir`` composed as its entry point would (Hydra re-initialised
    only when the directory changes: ``run.py`` and ``study.py`` have separate config trees)."""
    if _initialized_dir != [config_dir] or not GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
        initialize_config_dir(config_dir=str(config_dir), version_base=None)
        _initialized_dir[:] = [config_dir]
    return compose(config_name="config", overrides=overrides or [])


def compose_config(overrides: list[str] | None = None) -> DictConfig:
    """The training config as ``run.py`` would compose it."""
    return compose_from(CONF, overrides)


@pytest.fixture
def tiny_overrides() -> list[str]:
    return list(TINY)


# One torch thread: two unpinned OpenMP threads on a busy 2-core machine can be many times slower.
SCRIPT_ENV = {**os.environ, "WANDB_SILENT": "true", "HYDRA_FULL_ERROR": "1", "OMP_NUM_THREADS": "1"}


def run_script(
    script: str, args: list[str], cwd: Path, timeout: int = 600, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Run one of the project's entry points (``run.py``, ``study.py``) as a user would; ``env``:
    variables added to the suite's (a scheduler's address, say)."""
    return subprocess.run(
        [sys.executable, str(ROOT / script), *args],
        cwd=cwd,
        env={**SCRIPT_ENV, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def run_without_traceback(args: list[str], cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    """``run.py`` as a user runs it: without the suite's ``HYDRA_FULL_ERROR=1``, so config errors
    take their user-facing path (one line, exit 2; in a sweep, a failed job)."""
    env = {k: v for k, v in SCRIPT_ENV.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run(
        [sys.executable, str(ROOT / "run.py"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def auroc_of_final_gates(summary: dict, mask: str) -> float | None:
    """The gate AUROC a summary's own final gates give (what its ``gate_auroc`` must equal)."""
    from absmask_rl.run.records import gate_auroc

    alpha = summary["final_alpha"][mask]
    return gate_auroc(torch.tensor(list(alpha.values())), list(alpha))
