"""Controlled studies of §6: gradient dynamics of linear models (Study A, Fig. 3) and DQN policy
evaluation in a toy MDP (Study B, Fig. 4, 11, 12). ``python study.py study=<name>`` runs one;
:func:`run_study` is what that entry point calls.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from absmask_rl.studies import config_checks as checks

STUDIES = ("linear_regression", "toy_mdp")


def _module(name: str) -> Any:
    if name == "linear_regression":
        from absmask_rl.studies import linear_regression_study as module
    else:
        from absmask_rl.studies import toy_mdp_study as module
    return module


def validate(cfg: DictConfig) -> None:
    """Check every value of ``cfg`` before any work starts (raises ``StudyConfigError``)."""
    checks.check_choice("study.name", cfg.study.get("name"), STUDIES)
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise checks.StudyConfigError(f"seed={cfg.seed!r} is invalid; allowed values: integers >= 0")
    checks.check_positive_int("num_threads", cfg.num_threads)
    _module(cfg.study.name).validate(cfg)


def run_study(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Validate, then run the selected study, writing its outputs into ``run_dir``."""
    from absmask_rl.studies.outputs import save_config

    validate(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run_dir)
    torch.set_num_threads(cfg.num_threads)
    return _module(cfg.study.name).run(cfg, run_dir)
