"""Controlled studies of §6: gradient dynamics of linear models (Study A, Fig. 3) and DQN policy
evaluation in a toy MDP (Study B, Fig. 4, 11, 12). ``absmask-study study=<name>`` (``python
study.py`` in a checkout) runs one: :func:`main`, which calls :func:`run_study`.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from absmask_rl.studies import common

STUDIES = ("linear_regression", "toy_mdp")


def _module(name: str) -> Any:
    """The study's module, imported only when it runs (Study A needs no TorchRL)."""
    return importlib.import_module(f"absmask_rl.studies.{name}")


def validate(cfg: DictConfig) -> None:
    """Check every value of ``cfg`` before any work starts (raises ``StudyConfigError``)."""
    common.check("study.name", cfg.study.get("name"), common.choice(STUDIES))
    common.check("seed", cfg.seed, common.NON_NEGATIVE_INT)
    common.check("num_threads", cfg.num_threads, common.POSITIVE_INT)
    _module(cfg.study.name).validate(cfg)


def run_study(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Validate, then run the selected study, writing its outputs into ``run_dir``."""
    validate(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    torch.set_num_threads(cfg.num_threads)
    return _module(cfg.study.name).run(cfg, run_dir)


def _hydra_job(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    run_study(cfg, Path(HydraConfig.get().runtime.output_dir))


def main() -> None:
    """``absmask-study``: one study (``-m``: a sweep), its config from ``studies/conf``."""
    import hydra

    conf = Path(__file__).parent / "conf"
    hydra.main(config_path=str(conf), config_name="config", version_base=None)(_hydra_job)()
