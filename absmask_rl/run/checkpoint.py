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

Every committed file carries its own SHA-256: the serialised state, then a 40-byte trailer
(``MAGIC`` and the digest of what precedes it), verified before ``torch.load`` sees a byte. torch's
zip reader checks no CRC on load, so without it a flipped byte could load as other weights. A
mismatch is a :class:`CorruptCheckpointError` naming the file; files written before the trailer
existed load unverified. Whatever was never committed (a ``.partial`` that a commit does not need,
an atomic writer's temporary file) is removed by :func:`load`, with one log line, and never blocks
a resume.

Durable against a power cut, not only a crash: a rename can reach the disk before the data of the
file it names, so every file is ``fsync``-ed before the rename that commits it, and each directory
after the renames in it (the replay buffer's files before the commit, :func:`sync_files`).
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import random
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from absmask_rl.run import atomic
from absmask_rl.run.atomic import DiskFullError

log = logging.getLogger(__name__)

SCHEMA_VERSION = 3
JOB_STATE = "job_state.pt"
CHECKPOINT = "checkpoint.pt"
REPLAY_DIR = "replay"
MAGIC = b"absmask-sha256\x00\x00"  # 16 bytes, then the 32-byte digest: the trailer
TRAILER = len(MAGIC) + 32


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read back; the message names the file."""


class CorruptCheckpointError(CheckpointError):
    """A committed state file whose bytes are not the ones written (its checksum differs)."""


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
    """``torch.save`` of ``obj`` followed by its trailer (``MAGIC`` + SHA-256 of the payload)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    payload = buffer.getvalue()
    return payload + MAGIC + hashlib.sha256(payload).digest()


def _verified_payload(path: Path, data: bytes) -> bytes:
    """The payload of a file's bytes, its checksum verified (files without a trailer: as they are)."""
    if len(data) < TRAILER or data[-TRAILER:-32] != MAGIC:
        return data  # written before checkpoints carried a checksum
    payload, digest = data[:-TRAILER], data[-32:]
    if hashlib.sha256(payload).digest() != digest:
        raise CorruptCheckpointError(
            f"{path} is corrupt: its bytes differ from the ones written (checksum mismatch); no "
            "earlier checkpoint is kept: restore the job directory from a copy, or train the job again"
        )
    return payload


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
    data = Path(path).read_bytes()
    payload = _verified_payload(path, data)
    try:
        state = torch.load(io.BytesIO(payload), weights_only=True)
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


def _try_load(path: Path) -> dict | None:
    """A file's state, ``None`` where it cannot be read (empty, cut, corrupt)."""
    try:
        return _load(path)
    except (OSError, CheckpointError):
        return None


def remove_uncommitted(job_dir: Path, run_dirs: Sequence[Path]) -> None:
    """Remove what no commit needs: the job state's partial (a commit is its rename) and the atomic
    writer's temporary files (``.<name>.*.tmp``), each named in the log."""
    stale = [Path(job_dir) / f"{JOB_STATE}.partial"]
    for d in dict.fromkeys([Path(job_dir), *map(Path, run_dirs)]):
        stale += sorted(d.glob(".*.tmp"))
    for path in stale:
        if path.exists():
            path.unlink()
            log.info("removed %s: written for a commit that never happened", path)


def load(job_dir: Path, run_dirs: Sequence[Path]) -> tuple[dict, list[dict]]:
    """The committed checkpoint of a job: its job state and each seed's state (finishing a commit
    that a crash interrupted between the rename of two seeds). A seed's ``.partial`` that the
    commit does not need (of another frame, or unreadable: a kill while it was written) is
    removed, not read into the run."""
    remove_uncommitted(job_dir, run_dirs)
    job_state = _load(Path(job_dir) / JOB_STATE)
    frame = job_state["frame"]
    seed_states = []
    for run_dir in run_dirs:
        partial = run_dir / f"{CHECKPOINT}.partial"
        if partial.exists():
            pending = _try_load(partial)
            if pending is not None and pending.get("frame") == frame:
                os.replace(partial, run_dir / CHECKPOINT)  # the commit's last rename
            else:
                partial.unlink()
                log.info("removed %s: written for a commit that never happened", partial)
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
