"""Controlled studies of §6: gradient dynamics of linear models (Study A, Fig. 3) and DQN policy
evaluation in a toy MDP (Study B, Fig. 4, 11, 12). ``absmask-study study=<name>`` (``python
study.py`` in a checkout) runs one: :func:`main`, which calls :func:`run_study`.

A bad command line is one line and exit 2 before Hydra makes any directory, as ``absmask-run``
answers its own (:func:`config_errors`, with :mod:`absmask_rl.run.cli`'s preset check and
:func:`absmask_rl.run.config.compose`): an unknown preset, an unknown key, then each job's values
through the study's own :func:`validate`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from absmask_rl.studies import common

STUDIES = ("linear_regression", "toy_mdp")
CONF = Path(__file__).parent / "conf"
UNKNOWN_KEY = " is not a config key"
RUN_KEYS_HINT = "absmask-run --cfg job lists every key"  # run/config.py's tail, about run.py's config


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


def _unknown_key(line: str, choices: list[str], conf_dir: Path) -> str:
    """run/config.py's unknown-key line for this config: the study it is not a key of, and the
    keys its node has instead of ``absmask-run``'s hint."""
    from absmask_rl.run.config import compose

    cfg = compose(conf_dir, choices)  # the job's presets alone compose: the key was the error
    key = line.split(" ", 1)[0]
    prefix = key.rpartition(".")[0]
    node = OmegaConf.select(cfg, prefix) if prefix else cfg
    if key.startswith("study."):
        line = line.replace(UNKNOWN_KEY, f"{UNKNOWN_KEY} of study={cfg.study.name}", 1)
    if not isinstance(node, DictConfig):  # a key under a value (study.steps.x): no keys to list
        return line.replace(RUN_KEYS_HINT, "absmask-study --cfg job lists every key")
    return line.replace(
        RUN_KEYS_HINT, "allowed: " + ", ".join(f"{prefix}.{k}" if prefix else k for k in node)
    )


def job_error(job: Sequence[str], conf_dir: Path = CONF) -> str | None:
    """The first error of one job's config: composed once (Hydra's compose API, no directory
    made) and validated once; ``None`` if it passes or Hydra cannot compose it (Hydra then says
    why itself, in its own words)."""
    from absmask_rl.run.cli import SEARCHPATH
    from absmask_rl.run.config import ConfigError, compose

    overrides = [a for a in job if "=" in a and not a.startswith("-")]
    kept = [a for a in overrides if not a.lstrip("+~").startswith("hydra.") or SEARCHPATH in a]
    try:
        cfg = compose(conf_dir, kept)
    except ConfigError as e:  # a key the study lacks (no schema here: values are validate's)
        groups = {p.name for p in conf_dir.iterdir() if p.is_dir()}
        choices = [a for a in kept if a.split("=", 1)[0].lstrip("+") in groups or SEARCHPATH in a]
        return _unknown_key(str(e), choices, conf_dir) if UNKNOWN_KEY in str(e) else str(e)
    except Exception:
        return None
    try:
        validate(cfg)
    except common.StudyConfigError as e:
        return str(e)
    return None


def config_errors(argv: Sequence[str], conf_dir: Path = CONF) -> list[str]:
    """The one-line errors of the command line, before Hydra makes any directory, so a rejected
    config leaves nothing behind: an unknown preset (with the closest), then each job. A sweep
    (``-m``) is refused when any job it lists is (up to :data:`~absmask_rl.run.cli.MAX_JOBS`;
    later ones, and those an optimising sweeper samples, are validated as they start): a study's
    bad value is a typo, not a job to fail alone. Nothing for ``--help``, ``--cfg``..."""
    from absmask_rl.run.cli import INFO_FLAGS, sweep_jobs, unknown_choices
    from absmask_rl.run.jobs import is_multirun

    if any(a.split("=")[0] in INFO_FLAGS for a in argv):
        return []
    errors = unknown_choices(argv, conf_dir)
    if errors:
        return errors
    jobs, empty = sweep_jobs(argv) if is_multirun(argv) else ([list(argv)], [])
    if empty:
        return [f"the sweep has no job: {' '.join(empty)} expands to no value"]
    return [e for e in dict.fromkeys(job_error(job, conf_dir) for job in jobs) if e]


def _hydra_job(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    run_study(cfg, Path(HydraConfig.get().runtime.output_dir))


def main() -> None:
    """``absmask-study``: one study (``-m``: a sweep), its config from ``studies/conf``. Exit 2 with
    one line per error for a bad command line (:func:`config_errors`), before Hydra starts."""
    import hydra

    errors = config_errors(sys.argv[1:])
    if errors:
        print("\n".join(f"error: {line}" for line in errors), file=sys.stderr)
        sys.exit(2)
    hydra.main(config_path=str(CONF), config_name="config", version_base=None)(_hydra_job)()
