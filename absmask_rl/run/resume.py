"""``resume=true``: what a job directory holds decides what a run does, before anything is built.

Without ``resume``, a directory that holds a job is refused (:class:`JobExistsError`: nothing is
touched) unless ``overwrite=true`` starts it over. With it:

- no checkpoint (an empty or new directory, or a run stopped before its first evaluation): start
  fresh;
- every seed ``completed`` or ``diverged`` and the checkpoint at ``total_frames`` or beyond, or
  every seed ``diverged``: nothing to do (a re-run sweep skips its completed jobs);
- otherwise: continue from the last committed checkpoint, after checking that the config is the
  saved one (each seed's ``config.yaml``, and the config the checkpoint records it was trained
  with, so a hand-edited ``config.yaml`` cannot change a resumed run) but for ``resume``,
  ``replay_check``, ``total_frames`` (a longer budget extends the run) and the logging keys
  (``logger.*``, ``log_interval``); any other difference is an error listing them. A
  ``total_frames`` below the checkpoint's frame is refused (nothing to train); a
  ``job_state.pt`` missing beside committed seed checkpoints is refused, never a fresh start.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from absmask_rl.loops.replay import STORED_KEYS, ReplayLayoutError, checked_layout, file_names
from absmask_rl.run import checkpoint
from absmask_rl.run.config import ConfigError, load_saved_config, with_added_keys
from absmask_rl.run.job_search import JOB_EXISTS, holds_job

log = logging.getLogger(__name__)

MAY_DIFFER = (
    "resume",
    "overwrite",
    "replay_check",
    "total_frames",
    "algo.total_frames",
    "log_interval",
    "logger",
)


class ResumeConfigError(ConfigError):
    """The config of a resumed run is not the one its checkpoint was written with."""


class JobExistsError(ConfigError):
    """A fresh run pointed at a directory that holds a job."""


@dataclass
class Plan:
    """``completed``: the summaries of a job with nothing left to do; ``job_state`` and
    ``seed_states``: the checkpoint to continue from; both ``None``: start fresh."""

    completed: list[dict] | None = None
    job_state: dict | None = None
    seed_states: list[dict] | None = None
    budget_after_checkpoint: int | None = None  # what the stopped run had left to collect


def _flat(node: object, prefix: str = "") -> dict[str, object]:
    if isinstance(node, dict):
        out: dict[str, object] = {}
        for key, value in node.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def config_differences(saved: DictConfig, new: DictConfig) -> list[str]:
    """``key: saved -> new`` for every key that differs, but those that may (``MAY_DIFFER``)."""
    a = _flat(OmegaConf.to_container(saved, resolve=True))
    b = _flat(OmegaConf.to_container(new, resolve=True))
    differ = []
    for key in sorted(set(a) | set(b)):
        if any(key == k or key.startswith(k + ".") for k in MAY_DIFFER):
            continue
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            differ.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return differ


def start_over(job_dir: Path, run_dirs: Sequence[Path]) -> None:
    """``overwrite=true``: remove an earlier job's checkpoint and summaries (links themselves,
    never what they point at) before anything of the new run is written, so no crash can leave
    them beside the new run's files; the rest is rewritten as the run starts."""
    paths = [Path(job_dir) / checkpoint.JOB_STATE, *checkpoint.seed_files(run_dirs)]
    paths += [d / "summary.json" for d in run_dirs]
    removed = [p for p in paths if checkpoint.remove_plain(p)]
    if removed:
        log.info(
            "overwrite=true: removed the earlier job's %d checkpoint and summary files in %s",
            len(removed),
            job_dir,
        )


def plan(cfg: DictConfig, job_dir: Path, run_dirs: Sequence[Path], seed_cfgs: Sequence[DictConfig]) -> Plan:
    """What a run of ``cfg`` in ``job_dir`` does (see the module docstring)."""
    if not cfg.resume:
        if cfg.get("overwrite", False):
            start_over(job_dir, run_dirs)
        elif holds_job(job_dir):
            raise JobExistsError(JOB_EXISTS.format(job_dir=job_dir))
        return Plan()
    if not checkpoint.exists(job_dir):
        committed = [
            d / checkpoint.CHECKPOINT for d in run_dirs if os.path.lexists(d / checkpoint.CHECKPOINT)
        ]
        if committed:
            raise checkpoint.CheckpointError(
                f"{Path(job_dir) / checkpoint.JOB_STATE} is missing beside committed checkpoints "
                f"({', '.join(map(str, committed))}): the job cannot be resumed without it; restore "
                "it from a copy, or start over with overwrite=true"
            )
        log.info("resume=true: %s has no checkpoint yet (it stopped before its first): from frame 0", job_dir)
        return Plan()
    for run_dir, seed_cfg in zip(run_dirs, seed_cfgs, strict=True):
        saved_path = run_dir / "config.yaml"
        if not saved_path.exists():
            raise ResumeConfigError(f"resume=true: {saved_path} is missing, so {job_dir} is not this job's")
        try:
            saved = load_saved_config(saved_path)
        except Exception as e:  # cut, or not YAML
            raise ResumeConfigError(
                f"resume=true: {saved_path} is damaged ({type(e).__name__}); restore it from a copy "
                "(each seed's config.yaml is its job's config with its own seed)"
            ) from e
        # Both read with the keys added since: a key one of them lacks means its old value.
        differ = config_differences(saved, with_added_keys(seed_cfg.copy()))
        if differ:
            raise ResumeConfigError(
                f"resume=true: the config differs from {saved_path} in "
                + "; ".join(differ)
                + " (only resume, replay_check, total_frames and the logging keys may change)"
            )
    summaries = [_summary(run_dir / "summary.json") for run_dir in run_dirs]
    job_state, seed_states = checkpoint.load(job_dir, run_dirs)
    trained = with_added_keys(OmegaConf.create(job_state["config"]))  # what the checkpoint was trained with
    differ = config_differences(trained, with_added_keys(cfg.copy()))
    if differ:
        raise ResumeConfigError(
            f"resume=true: the config differs from the one {job_dir / checkpoint.JOB_STATE} was "
            "trained with in " + "; ".join(differ) + " (config.yaml edited by hand?"
            " only resume, replay_check, total_frames and the logging keys may change)"
        )
    replay = job_state["replay"]
    if replay is not None and replay["layout"] is not None:  # before anything is built or rewritten
        try:
            checked_layout(
                replay["layout"],
                Path(job_dir) / checkpoint.REPLAY_DIR / "storage",
                replay["capacity"],
                file_names(STORED_KEYS),
            )
        except (OSError, ReplayLayoutError) as e:
            raise checkpoint.CheckpointError(
                f"the replay buffer in {Path(job_dir) / checkpoint.REPLAY_DIR} cannot be loaded "
                f"({type(e).__name__}: {e}); restore it from a copy, or train the job again"
            ) from e
    statuses = [None if s is None else s.get("status") for s in summaries]
    frame = job_state["frame"]
    if all(s == "diverged" for s in statuses):  # the run stopped: nothing left that trains
        return Plan(completed=summaries)
    if all(s in ("completed", "diverged") for s in statuses) and frame >= cfg.total_frames:
        return Plan(completed=summaries)
    if frame > cfg.total_frames:
        raise ResumeConfigError(
            f"resume=true: total_frames={cfg.total_frames} is below the checkpoint's frame {frame}, "
            "so there is nothing to train (a larger total_frames extends the job)"
        )
    budget = max(0, int(load_saved_config(run_dirs[0] / "config.yaml").total_frames) - frame)
    return Plan(None, job_state, seed_states, budget_after_checkpoint=budget)


def _summary(path: Path) -> dict | None:
    """A run's ``summary.json``, or ``None`` where there is none or it is damaged (said in the log;
    it is written again when the resumed run ends, and the checkpoint holds what resuming needs)."""
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        log.warning("%s is damaged (%s): resuming from the checkpoint without it", path, type(e).__name__)
        return None
    if not isinstance(summary, dict) or not isinstance(summary.get("frames", 0), int):
        log.warning("%s is not a run summary: resuming from the checkpoint without it", path)
        return None
    return summary
