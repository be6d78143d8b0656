"""``resume=true``: what a job directory holds decides what a run does, before anything is built.

- no checkpoint (an empty or new directory, or a run stopped before its first evaluation): start
  fresh;
- every seed ``completed`` or ``diverged`` and the checkpoint at ``total_frames`` or beyond, or
  every seed ``diverged``: nothing to do (a re-run sweep skips its completed jobs);
- otherwise: continue from the last committed checkpoint, after checking that the config is the
  saved one (each seed's ``config.yaml``, and the config the checkpoint records it was trained
  with, so a hand-edited ``config.yaml`` cannot change a resumed run) but for ``resume``,
  ``replay_check``, ``total_frames`` (a longer budget extends the run) and the logging keys
  (``logger.*``, ``log_interval``); any other difference is an error listing them.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from absmask_rl.run import checkpoint
from absmask_rl.run.config import ConfigError, load_saved_config, with_added_keys

log = logging.getLogger(__name__)

MAY_DIFFER = ("resume", "replay_check", "total_frames", "algo.total_frames", "log_interval", "logger")


class ResumeConfigError(ConfigError):
    """The config of a resumed run is not the one its checkpoint was written with."""


@dataclass
class Plan:
    """``completed``: the summaries of a job with nothing left to do; ``job_state`` and
    ``seed_states``: the checkpoint to continue from; both ``None``: start fresh."""

    completed: list[dict] | None = None
    job_state: dict | None = None
    seed_states: list[dict] | None = None
    frames_after_checkpoint: int | None = None  # collected after it (``None``: unknown, a SIGKILL)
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


def plan(cfg: DictConfig, job_dir: Path, run_dirs: Sequence[Path], seed_cfgs: Sequence[DictConfig]) -> Plan:
    """What a run of ``cfg`` in ``job_dir`` does (see the module docstring)."""
    if not cfg.resume:
        return Plan()
    if not checkpoint.exists(job_dir):  # run.py refused a directory with no job at all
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
    if "config" in job_state:  # the config the checkpoint was trained with (older ones: no record)
        trained = with_added_keys(OmegaConf.create(job_state["config"]))
        differ = config_differences(trained, with_added_keys(cfg.copy()))
        if differ:
            raise ResumeConfigError(
                f"resume=true: the config differs from the one {job_dir / checkpoint.JOB_STATE} was "
                "trained with in " + "; ".join(differ) + " (config.yaml edited by hand?"
                " only resume, replay_check, total_frames and the logging keys may change)"
            )
    statuses = [None if s is None else s.get("status") for s in summaries]
    if all(s == "diverged" for s in statuses):  # the run stopped: nothing left that trains
        return Plan(completed=summaries)
    done = all(s in ("completed", "diverged") for s in statuses)
    if done and job_state["frame"] >= cfg.total_frames:
        return Plan(completed=summaries)
    after = _after(summaries, job_state)
    budget = max(0, int(OmegaConf.load(run_dirs[0] / "config.yaml").total_frames) - job_state["frame"])
    return Plan(None, job_state, seed_states, frames_after_checkpoint=after, budget_after_checkpoint=budget)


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


def _after(summaries: list[dict | None], job_state: dict) -> int | None:
    """Frames the stopped run collected after its checkpoint, as its summaries tell: none after a
    completed run or a signal's checkpoint, up to the summary's count after an error, unknown
    when a summary is missing or older than the checkpoint (a SIGKILL leaves it so)."""
    frame = job_state["frame"]
    if any(s is None or not isinstance(s.get("frames"), int) or s["frames"] < frame for s in summaries):
        return None
    ended = ("completed", "interrupted", "diverged")
    if all(s["frames"] == frame and s.get("status") in ended for s in summaries):
        return 0
    return max(s["frames"] for s in summaries) - frame
