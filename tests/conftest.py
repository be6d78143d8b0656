"""Shared fixtures: Hydra composition of the project's real config, tiny budgets."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"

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


def compose_config(overrides: list[str] | None = None) -> DictConfig:
    """The project's config as ``run.py`` would compose it (Hydra initialised once per session)."""
    if not GlobalHydra.instance().is_initialized():
        initialize_config_dir(config_dir=str(CONF), version_base=None)
    return compose(config_name="config", overrides=overrides or [])


@pytest.fixture
def tiny_overrides() -> list[str]:
    return list(TINY)
