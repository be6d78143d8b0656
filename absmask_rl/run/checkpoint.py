"""Checkpoint = the whole experiment state, so a preempted job resumes where it stopped.

Files (run-directory schema 3, documented in the README):

- ``<run dir>/checkpoint.pt``, one per seed: that seed's agent (networks, targets, masks,
  optimizers, SAC's entropy coefficient, TD3's update counter), as the seed run alone holds it.
- ``<job dir>/job_state.pt``: what the job's seeds share or only the job knows: the frame, every
  random stream (torch, numpy and Python's global generators; each seed's exploration, replay,
  evaluation-distractor generators; every sub-env's task random state and the distractors' noise
  generators, taken before the current episode's reset, and the training env's actions since,
  see :mod:`absmask_rl.envs.snapshot`),
  PPO's running normalisers, the replay buffer's length and write cursor, the evaluation
  schedule and counters, the wall time and the wandb run ids.
- ``<job dir>/replay/``: the replay buffer, TorchRL's memory-mapped storage, written as it fills,
  so a checkpoint writes its metadata only (a few KB), never the buffer.

A checkpoint is committed in two phases: every seed's ``checkpoint.pt.partial``, then
``job_state.pt`` atomically (``os.replace``: the commit), then each partial is renamed over its
``checkpoint.pt``. A crash at any point leaves either the previous checkpoint or the new one, never
a mix (loading finishes an interrupted rename). Everything is plain tensors and containers, loaded
with ``torch.load(weights_only=True)``.

A full disk (``ENOSPC``, ``EDQUOT``) while writing any of these files is a
:class:`~absmask_rl.run.atomic.DiskFullError` naming the file and the bytes the checkpoint needs;
the partial files are removed, so the previous checkpoint stays the committed one.

Durable against a power cut, not only a crash: a rename can reach the disk before the data of the
file it names, so every file is ``fsync``-ed before the rename that commits it, and each directory
after the renames in it (the replay buffer's files before the commit, :func:`sync_files`).
"""

from __future__ import annotations

import io
import os
import random
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from absmask_rl.run import atomic
from absmask_rl.run.atomic import DiskFullError

SCHEMA_VERSION = 3
JOB_STATE = "job_state.pt"
CHECKPOINT = "checkpoint.pt"
REPLAY_DIR = "replay"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read back; the message names the file."""


def global_rng_state() -> dict:
    """torch's, numpy's and Python's global generators (and CUDA's, when there is one)."""
    _, keys, pos, has_gauss, gauss = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
        "numpy": {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": random.getstate(),
    }


def load_global_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if state["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state(
        ("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"])
    )
    version, internal, gauss_next = state["python"]
    random.setstate((version, tuple(internal), gauss_next))


def generator_states(generators: Sequence[torch.Generator]) -> list[torch.Tensor]:
    return [g.get_state() for g in generators]


def load_generator_states(generators: Sequence[torch.Generator], states: Sequence[torch.Tensor]) -> None:
    for g, s in zip(generators, states, strict=True):
        g.set_state(s)


def _serialized(obj: dict) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def _write_synced(data: bytes, path: Path) -> None:
    """``data`` into ``path``, on disk before this returns; a full disk is a :class:`DiskFullError`."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            atomic.write_all(fd, data)
        finally:
            os.close(fd)
    except OSError as e:
        if e.errno in atomic.NO_SPACE:
            raise DiskFullError(path, len(data), e) from e
        raise


def _sync_directories(directories: Sequence[Path]) -> None:
    for directory in dict.fromkeys(Path(d) for d in directories):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def sync_files(root: Path) -> None:
    """``fsync`` every file below ``root`` (a memory-mapped replay buffer: its dirty pages) and
    their directories."""
    directories = [Path(root)]
    for path in Path(root).rglob("*"):
        if path.is_dir():
            directories.append(path)
        elif path.is_file():
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    _sync_directories(directories)


def save(job_dir: Path, run_dirs: Sequence[Path], job_state: dict, seed_states: Sequence[dict]) -> None:
    """Write one checkpoint of the job: the seeds' partial files, the commit, the renames, each
    on disk before the next step depends on it. Every file is serialised in memory first, so a
    write that runs out of space is one :class:`DiskFullError` naming the bytes the checkpoint
    needs; its partial files are removed and the previous checkpoint stays the committed one."""
    frame = job_state["frame"]
    job_dir = Path(job_dir)
    files = [
        (d / f"{CHECKPOINT}.partial", _serialized({"schema_version": SCHEMA_VERSION, **s, "frame": frame}))
        for d, s in zip(run_dirs, seed_states, strict=True)
    ]
    job_partial = job_dir / f"{JOB_STATE}.partial"
    files.append((job_partial, _serialized({"schema_version": SCHEMA_VERSION, **job_state})))
    try:
        for path, data in files:
            _write_synced(data, path)
    except DiskFullError as e:
        for path, _ in files:
            path.unlink(missing_ok=True)
        raise DiskFullError(e.path, sum(len(data) for _, data in files), e.__cause__) from e.__cause__
    except BaseException:
        for path, _ in files:
            path.unlink(missing_ok=True)
        raise
    _sync_directories([*run_dirs, job_dir])  # the partials' names
    os.replace(job_partial, job_dir / JOB_STATE)  # the commit
    _sync_directories([job_dir])
    for run_dir in run_dirs:
        os.replace(run_dir / f"{CHECKPOINT}.partial", run_dir / CHECKPOINT)
    _sync_directories(run_dirs)


def _load(path: Path) -> dict:
    try:
        state = torch.load(path, weights_only=True)
    except Exception as e:
        raise CheckpointError(
            f"{path} is truncated or corrupt and cannot be resumed from ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(state, dict) or state.get("schema_version") != SCHEMA_VERSION:
        found = state.get("schema_version") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(
            f"{path} has schema version {found!r}; this version resumes schema {SCHEMA_VERSION}"
        )
    return state


def exists(job_dir: Path) -> bool:
    return (Path(job_dir) / JOB_STATE).exists()


def load(job_dir: Path, run_dirs: Sequence[Path]) -> tuple[dict, list[dict]]:
    """The committed checkpoint of a job: its job state and each seed's state (finishing a commit
    that a crash interrupted between the rename of two seeds)."""
    job_state = _load(Path(job_dir) / JOB_STATE)
    frame = job_state["frame"]
    seed_states = []
    for run_dir in run_dirs:
        partial = run_dir / f"{CHECKPOINT}.partial"
        if partial.exists():
            pending = _load(partial)
            if pending["frame"] == frame:
                os.replace(partial, run_dir / CHECKPOINT)
            else:
                partial.unlink()  # written for a commit that never happened
        path = run_dir / CHECKPOINT
        if not path.exists():
            raise CheckpointError(f"{path} is missing: the job state at {Path(job_dir) / JOB_STATE} needs it")
        state = _load(path)
        if state["frame"] != frame:
            raise CheckpointError(
                f"{path} is at frame {state['frame']} but {Path(job_dir) / JOB_STATE} at frame {frame}"
            )
        seed_states.append(state)
    return job_state, seed_states
