"""Checkpoint = the whole experiment state, so a preempted job resumes where it stopped.

Files (run-directory schema 4, documented in ``docs/run-directory.md``):

- ``<run dir>/checkpoint.pt``, one per seed: that seed's agent (networks, targets, masks,
  optimizers, SAC's entropy coefficient, TD3's update counter), as the seed run alone holds it.
- ``<job dir>/job_state.pt``: what the job's seeds share or only the job knows: the frame, every
  random stream (torch, numpy and Python's global generators; each seed's exploration, replay,
  evaluation-distractor generators; every sub-env's task random state and the distractors' noise
  generators, taken before the current episode's reset, and the training env's actions since,
  see :mod:`absmask_rl.envs.env`),
  PPO's running normalisers, the replay buffer's length and write cursor, the evaluation
  schedule and counters, the wall time and the wandb run ids.
- ``<job dir>/replay/``: the replay buffer, TorchRL's memory-mapped storage, written as it fills,
  so a checkpoint ``fsync``-s its files and records their layout, never the buffer.

A checkpoint is committed in two phases: every seed's ``checkpoint.pt.partial``, then
``job_state.pt`` atomically (``os.replace``: the commit), then each partial is renamed over its
``checkpoint.pt``. A crash at any point leaves either the previous checkpoint or the new one, never
a mix (loading finishes an interrupted rename). Everything is plain tensors and containers, loaded
with ``torch.load(weights_only=True)``; a file holding anything else is refused in one line.

**Whose a file is.** A job directory is data that travels (a colleague's copy, a tarball), so each
seed's file carries its job's random ``job_id``, its ``seed`` and the ``frame``, and
``job_state.pt`` lists the SHA-256 of each seed's file it was committed with. A resume takes only
those files: a swapped, foreign, stale or missing one is a :class:`CheckpointError` naming it.
Every write opens its file with ``O_EXCL | O_NOFOLLOW`` after removing what was there (a link
itself, never what it points at), so nothing written lands outside the job directory.

A full disk (``ENOSPC``, ``EDQUOT``) while writing any of these files is a
:class:`~absmask_rl.run.atomic.DiskFullError` naming the file and the bytes the checkpoint needs;
the partial files are removed, so the previous checkpoint stays the committed one.

Every committed file carries its own SHA-256: the serialised state, then a 48-byte trailer
(``MAGIC`` and the digest of what precedes it), verified before ``torch.load`` sees a byte. torch's
zip reader checks no CRC on load, so without it a flipped byte could load as other weights. A
mismatch, or a file without the trailer, is a :class:`CorruptCheckpointError` naming the file (a
file of an older schema: one line naming its version). Whatever was never committed (a
``.partial`` that a commit does not need, an atomic writer's temporary file) is removed by the
trainer's :func:`load`, with one log line, and never blocks a resume; a reader's load
(``writable=False``) changes nothing.

Durable against a power cut, not only a crash: a rename can reach the disk before the data of the
file it names, so every file is ``fsync``-ed before the rename that commits it, and each directory
after the renames in it (the replay buffer's files before the commit, :func:`sync_files`).
"""

from __future__ import annotations

import errno
import hashlib
import io
import logging
import os
import pickle
import random
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from absmask_rl.run import atomic, job_lock
from absmask_rl.run.atomic import DiskFullError

log = logging.getLogger(__name__)

SCHEMA_VERSION = 4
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


def _digest(data: bytes) -> str:
    """The SHA-256 a serialised file's trailer carries, as hex (what ``job_state.pt`` lists)."""
    return data[-32:].hex()


def _verified_payload(path: Path, data: bytes) -> bytes:
    """The payload of a file's bytes, its checksum verified."""
    if len(data) < TRAILER or data[-TRAILER:-32] != MAGIC:
        _refuse_older(path, data)
        raise CorruptCheckpointError(
            f"{path} is truncated or corrupt (it ends without its checksum trailer): restore the "
            "job directory from a copy, or train the job again"
        )
    payload, digest = data[:-TRAILER], data[-32:]
    if hashlib.sha256(payload).digest() != digest:
        raise CorruptCheckpointError(
            f"{path} is corrupt: its bytes differ from the ones written (checksum mismatch); no "
            "earlier checkpoint is kept: restore the job directory from a copy, or train the job again"
        )
    return payload


def _refuse_older(path: Path, data: bytes) -> None:
    """A file of an older schema (before every file carried a trailer) is refused naming its
    version; anything else without a trailer is damage, said by the caller."""
    try:
        state = torch.load(io.BytesIO(data), weights_only=True)
    except Exception:
        return
    if isinstance(state, dict) and state.get("schema_version") != SCHEMA_VERSION:
        _wrong_version(path, state.get("schema_version"))


def _wrong_version(path: Path, found: object) -> None:
    raise CheckpointError(
        f"{path} has schema version {found!r}; this version reads schema {SCHEMA_VERSION} only "
        "(train the job again, or resume it with the release that wrote it)"
    )


def _write_synced(data: bytes, path: Path) -> None:
    """``data`` into a new ``path``, on disk before this returns; a full disk is a
    :class:`DiskFullError`. Whatever ``path`` was (a stale file, a link, dangling or not) is
    removed first and the file is created with ``O_EXCL | O_NOFOLLOW``: a job directory copied
    from elsewhere cannot make a checkpoint write outside it."""
    remove_plain(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
        try:
            atomic.write_all(fd, data)
        finally:
            os.close(fd)
    except OSError as e:
        if e.errno in atomic.NO_SPACE:
            raise DiskFullError(path, len(data), e) from e
        raise


def remove_plain(path: Path) -> bool:
    """Remove ``path`` if anything is there, a link included (dangling or not: the link itself,
    never what it points at); returns whether something was removed."""
    if not os.path.lexists(path):
        return False
    if Path(path).is_dir() and not Path(path).is_symlink():
        raise CheckpointError(f"{path} is a directory where the job keeps a file: remove it")
    os.unlink(path)
    return True


def _sync_directories(directories: Sequence[Path]) -> None:
    for directory in dict.fromkeys(Path(d) for d in directories):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def sync_files(paths: Sequence[Path]) -> None:
    """``fsync`` each of ``paths`` (a memory-mapped replay buffer's files: their dirty pages) and
    their directories."""
    for path in paths:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    _sync_directories([Path(p).parent for p in paths])


def save(
    job_dir: Path,
    run_dirs: Sequence[Path],
    job_state: dict,
    seed_states: Sequence[dict],
) -> None:
    """Write one checkpoint of the job: the seeds' partial files, the commit, the renames, each
    on disk before the next step depends on it. Each seed's file carries the job's id, its seed
    and the frame; ``job_state.pt`` lists the digest of every seed's file it is committed with,
    so a resume takes no seed's file that is not the one committed beside it. Every file is
    serialised in memory first, so a write that runs out of space is one :class:`DiskFullError`
    naming the bytes the checkpoint needs; its partial files are removed and the previous
    checkpoint stays the committed one."""
    frame, job_id = job_state["frame"], job_state["job_id"]
    job_dir = Path(job_dir)
    files = [
        (
            d / f"{CHECKPOINT}.partial",
            _serialized(
                {"schema_version": SCHEMA_VERSION, **s, "job_id": job_id, "seed": seed, "frame": frame}
            ),
        )
        for d, s, seed in zip(run_dirs, seed_states, job_state["seeds"], strict=True)
    ]
    committed = {**job_state, "checkpoints": [_digest(data) for _, data in files]}
    job_partial = job_dir / f"{JOB_STATE}.partial"
    files.append((job_partial, _serialized({"schema_version": SCHEMA_VERSION, **committed})))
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


def _read(path: Path) -> bytes:
    """A state file's bytes; a link is refused (a job directory holds plain files)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise CheckpointError(
                f"{path} is a symbolic link; a job directory holds plain files only"
            ) from None
        raise
    with os.fdopen(fd, "rb") as f:
        return f.read()


def _parse(path: Path, data: bytes) -> dict:
    payload = _verified_payload(path, data)
    try:
        state = torch.load(io.BytesIO(payload), weights_only=True)
    except pickle.UnpicklingError:
        raise CheckpointError(
            f"{path} holds pickled objects, not plain tensors: it was not written by this package "
            "and is never loaded"
        ) from None
    except Exception as e:
        raise CheckpointError(
            f"{path} is truncated or corrupt and cannot be resumed from ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(state, dict) or state.get("schema_version") != SCHEMA_VERSION:
        _wrong_version(path, state.get("schema_version") if isinstance(state, dict) else type(state).__name__)
    return state


def _load(path: Path) -> dict:
    return _parse(path, _read(path))


def exists(job_dir: Path) -> bool:
    return os.path.lexists(Path(job_dir) / JOB_STATE)


def seed_files(run_dirs: Sequence[Path]) -> list[Path]:
    """The seeds' checkpoint files that are there, committed or partial."""
    return [
        d / name
        for d in run_dirs
        for name in (CHECKPOINT, f"{CHECKPOINT}.partial")
        if os.path.lexists(d / name)
    ]


def remove_uncommitted(job_dir: Path, run_dirs: Sequence[Path]) -> None:
    """Remove what no commit needs: the job state's partial (a commit is its rename) and the atomic
    writer's temporary files (``.<name>.*.tmp``), each named in the log; links are removed, never
    followed."""
    stale = [Path(job_dir) / f"{JOB_STATE}.partial"]
    for d in dict.fromkeys([Path(job_dir), *map(Path, run_dirs)]):
        stale += sorted(d.glob(".*.tmp"))
    for path in stale:
        if remove_plain(path):
            log.info("removed %s: written for a commit that never happened", path)


def _seed_state(job_path: Path, job_state: dict, run_dir: Path, k: int, writable: bool) -> dict:
    """Seed ``k``'s committed state: its ``checkpoint.pt``, or the partial that a crash left
    between the commit and its rename (renamed into place when ``writable``). Anything else is
    refused, naming what it is: another job's file, another seed's, another frame's."""
    digest, seed = job_state["checkpoints"][k], job_state["seeds"][k]
    path, partial = run_dir / CHECKPOINT, run_dir / f"{CHECKPOINT}.partial"
    if os.path.lexists(partial):
        try:
            data = _read(partial)
        except (OSError, CheckpointError):
            data = b""
        if len(data) >= TRAILER and _digest(data) == digest:
            state = _parse(partial, data)
            if writable:
                os.replace(partial, path)  # the commit's last rename
            return state
        if writable:
            remove_plain(partial)
            log.info("removed %s: written for a commit that never happened", partial)
    if not os.path.lexists(path):
        raise CheckpointError(f"{path} is missing: {job_path} (frame {job_state['frame']}) needs it")
    data = _read(path)
    state = _parse(path, data)
    if _digest(data) == digest:
        return state
    if state.get("job_id") != job_state["job_id"]:
        raise CheckpointError(
            f"{path} belongs to another job (job id {state.get('job_id')}, not {job_state['job_id']})"
        )
    if state.get("seed") != seed:
        raise CheckpointError(
            f"{path} is seed {state.get('seed')}'s checkpoint, not seed {seed}'s (swapped?)"
        )
    raise CheckpointError(
        f"{path} is at frame {state.get('frame')}, not the checkpoint {job_path} was committed with "
        f"(frame {job_state['frame']})"
    )


def load(job_dir: Path, run_dirs: Sequence[Path], writable: bool = True) -> tuple[dict, list[dict]]:
    """The committed checkpoint of a job: its job state and each seed's state, each the file
    ``job_state.pt`` lists by digest (finishing a commit that a crash interrupted between the
    rename of two seeds). ``writable=False`` (the readers, ``evaluate.py``): nothing in the
    job is removed or renamed; while a trainer holds the job, a commit it makes meanwhile is read
    again (a job no trainer holds is read once: its errors are its files')."""
    job_path = Path(job_dir) / JOB_STATE
    for attempt in range(1 if writable else 20):
        if writable:
            remove_uncommitted(job_dir, run_dirs)
        try:
            job_state = _load(job_path)
            if len(job_state["seeds"]) != len(run_dirs):
                raise CheckpointError(
                    f"{job_path} holds {len(job_state['seeds'])} seeds, the config {len(run_dirs)}"
                )
            seeds = [_seed_state(job_path, job_state, d, k, writable) for k, d in enumerate(run_dirs)]
            return job_state, seeds
        except (CheckpointError, FileNotFoundError):
            if writable or attempt == 19 or not job_lock.is_held(Path(job_dir)):
                raise
            time.sleep(0.05)  # a trainer's commit in flight: read its result
    raise AssertionError("unreachable")
