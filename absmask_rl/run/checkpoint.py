"""Checkpoint = the whole experiment state, so a preempted job resumes where it stopped: how a
job's state is written, read back, checked and continued.

Files (run-directory schema 5, documented in ``docs/run-directory.md``):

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

A checkpoint is committed in two phases (:func:`write`): every seed's ``checkpoint.pt.partial``,
then ``job_state.pt`` atomically (``os.replace``: the commit), then each partial is renamed over
its ``checkpoint.pt``. A crash at any point leaves either the previous checkpoint or the new one,
never a mix (loading finishes an interrupted rename). Everything is plain tensors and containers,
loaded with ``torch.load(weights_only=True)``; a file holding anything else is refused in one line.

**Whose a file is.** A job directory is data that travels (a colleague's copy, a tarball), so each
seed's file carries its job's random ``job_id``, its ``seed`` and the ``frame``, and
``job_state.pt`` lists the SHA-256 of each seed's file it was committed with. A resume takes only
those files: a swapped, foreign, stale or missing one is a :class:`CheckpointError` naming it.
Every write replaces what was there (a link itself, never what it points at), so nothing written
lands outside the job directory.

A full disk (``ENOSPC``, ``EDQUOT``) while writing any of these files is a
:class:`~absmask_rl.run.jobs.DiskFullError` naming the file and the bytes the checkpoint needs;
the partial files are removed, so the previous checkpoint stays the committed one.

Every committed file carries its own SHA-256: the serialised state, then a 48-byte trailer
(``MAGIC`` and the digest of what precedes it), verified before ``torch.load`` sees a byte. torch's
zip reader checks no CRC on load, so without it a flipped byte could load as other weights. A
mismatch, or a file without the trailer, is a :class:`CorruptCheckpointError` naming the file. A
file of another schema version is refused in one line naming its version and the one this
release reads. Whatever was never committed (a ``.partial`` that a commit does not need, an atomic
writer's temporary file) is removed by the trainer's :func:`load`, with one log line, and never
blocks a resume; a reader's load (``writable=False``) changes nothing.

Durable against a power cut, not only a crash: a rename can reach the disk before the data of the
file it names, so every file is ``fsync``-ed before the rename that commits it, and each directory
after the renames in it (the replay buffer's files before the commit).

**An experiment's state** (:func:`capture`, :func:`restore`): restoring order matters: the agent,
envs, replay, evaluator and monitor first, the global random generators last, since building and
loading may draw from them. A resumed run then builds its collector, whose first reset replays the
reset of the interrupted episode, and which re-steps that episode's actions up to the checkpoint.

**What a job directory decides** (``resume=true``, :func:`plan`), before anything is built. Without
``resume``, a directory that holds a job is refused (:class:`JobExistsError`: nothing is touched)
unless ``overwrite=true`` starts it over. With it:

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

import hashlib
import io
import json
import logging
import os
import pickle
import random
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.record.loggers import Logger, WandbLogger

from absmask_rl.algos.agent import Agent, IncompatibleStateError
from absmask_rl.envs.env import distractor_transform, env_state, load_env_state, resume_state
from absmask_rl.loops.replay import STORED_KEYS, ReplayLayoutError, checked_layout, file_names
from absmask_rl.methods.base import Method
from absmask_rl.run import jobs
from absmask_rl.run.config import ConfigError
from absmask_rl.run.jobs import DiskFullError
from absmask_rl.run.monitor import TrainingMonitor
from absmask_rl.run.records import SCHEMA_VERSION, RunRecords
from absmask_rl.run.seeding import Seeds

log = logging.getLogger(__name__)

JOB_STATE = "job_state.pt"
CHECKPOINT = "checkpoint.pt"
REPLAY_DIR = "replay"
MAGIC = b"absmask-sha256\x00\x00"  # 16 bytes, then the 32-byte digest: the trailer
TRAILER = len(MAGIC) + 32
MAY_DIFFER = (
    "resume",
    "overwrite",
    "replay_check",
    "total_frames",
    "algo.total_frames",
    "log_interval",
    "logger",
)


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read back; the message names the file."""


class CorruptCheckpointError(CheckpointError):
    """A committed state file whose bytes are not the ones written (its checksum differs)."""


class ReplayCorruptError(CheckpointError):
    """The replay buffer's files differ from what the checkpoint committed."""


class ResumeConfigError(ConfigError):
    """The config of a resumed run is not the one its checkpoint was written with."""


class JobExistsError(ConfigError):
    """A fresh run pointed at a directory that holds a job."""


# -- random streams ---------------------------------------------------------------------------


@dataclass
class Experiment:
    """Everything one job is made of, built from the config before any step is taken; what this
    module saves and restores."""

    cfg: DictConfig
    job_dir: Path
    job_id: str  # drawn when the job starts; every checkpoint file of the job carries it
    run_dirs: list[Path]
    seed_cfgs: list[DictConfig]
    seeds: list[Seeds]
    train_env: TransformedEnv
    eval_env: TransformedEnv | None
    method: Method
    agent: Agent
    replay: TensorDictReplayBuffer | None
    records: list[RunRecords]
    loggers: list[Logger | None]
    monitor: TrainingMonitor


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


def _load_generators(generators: Sequence[torch.Generator], states: Sequence[torch.Tensor]) -> None:
    for g, s in zip(generators, states, strict=True):
        g.set_state(s)


# -- the files --------------------------------------------------------------------------------


def _serialized(obj: dict) -> bytes:
    """``torch.save`` of ``obj`` followed by its trailer (``MAGIC`` + SHA-256 of the payload)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    payload = buffer.getvalue()
    return payload + MAGIC + hashlib.sha256(payload).digest()


def _digest(data: bytes) -> str:
    """The SHA-256 a serialised file's trailer carries, as hex (what ``job_state.pt`` lists)."""
    return data[-32:].hex()


def _wrong_version(path: Path, found: object) -> None:
    raise CheckpointError(
        f"{path} has schema version {found!r}; this version reads schema {SCHEMA_VERSION} only "
        "(train the job again, or resume it with the release that wrote it)"
    )


def _verified_payload(path: Path, data: bytes) -> bytes:
    """The payload of a file's bytes, its checksum verified. A file without the trailer is damage,
    or a file of a schema before every file carried one (3 and earlier: refused naming it)."""
    if len(data) < TRAILER or data[-TRAILER:-32] != MAGIC:
        try:
            state = torch.load(io.BytesIO(data), weights_only=True)
        except Exception:
            state = None
        if isinstance(state, dict) and state.get("schema_version") != SCHEMA_VERSION:
            _wrong_version(path, state.get("schema_version"))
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


def remove_plain(path: Path, tree: bool = False) -> bool:
    """Remove ``path`` if anything is there, a link included (dangling or not: the link itself,
    never what it points at); a directory only with ``tree`` (with what it holds: the links
    inside, wandb's, unlinked, never followed); returns whether something was removed."""
    if not os.path.lexists(path):
        return False
    if path.is_dir() and not path.is_symlink():
        if not tree:
            raise CheckpointError(f"{path} is a directory where the job keeps a file: remove it")
        shutil.rmtree(path)
    else:
        os.unlink(path)
    return True


def write(job_dir: Path, run_dirs: Sequence[Path], job_state: dict, seed_states: Sequence[dict]) -> None:
    """Write one checkpoint of the job: the seeds' partial files, the commit, the renames, each
    on disk before the next step depends on it. Each seed's file carries the job's id, its seed
    and the frame; ``job_state.pt`` lists the digest of every seed's file it is committed with,
    so a resume takes no seed's file that is not the one committed beside it. Every file is
    serialised in memory first, so a write that runs out of space is one :class:`DiskFullError`
    naming the bytes the checkpoint needs; its partial files are removed and the previous
    checkpoint stays the committed one."""
    frame, job_id, job_dir = job_state["frame"], job_state["job_id"], Path(job_dir)
    own = {"schema_version": SCHEMA_VERSION, "job_id": job_id, "frame": frame}
    files = [
        (d / f"{CHECKPOINT}.partial", _serialized({**s, **own, "seed": seed}))
        for d, s, seed in zip(run_dirs, seed_states, job_state["seeds"], strict=True)
    ]
    committed = {**job_state, "checkpoints": [_digest(data) for _, data in files]}
    job_partial = job_dir / f"{JOB_STATE}.partial"
    files.append((job_partial, _serialized({"schema_version": SCHEMA_VERSION, **committed})))
    try:
        for path, data in files:
            remove_plain(path)  # a directory in its place is said; a link is replaced, never followed
            jobs.write_bytes(path, data, sync_directory=False)
    except BaseException as e:
        for path, _ in files:
            path.unlink(missing_ok=True)
        if isinstance(e, DiskFullError):
            raise DiskFullError(e.path, sum(len(data) for _, data in files), e.__cause__) from e.__cause__
        raise
    jobs.fsync_paths([*run_dirs, job_dir])  # the partials' names
    os.replace(job_partial, job_dir / JOB_STATE)  # the commit
    jobs.fsync_paths([job_dir])
    for run_dir in run_dirs:
        os.replace(run_dir / f"{CHECKPOINT}.partial", run_dir / CHECKPOINT)
    jobs.fsync_paths(run_dirs)


def _read(path: Path) -> bytes:
    """A state file's bytes; a link is refused (a job directory holds plain files)."""
    with os.fdopen(jobs.open_plain(path, os.O_RDONLY, CheckpointError), "rb") as f:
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


def _remove_uncommitted(job_dir: Path, run_dirs: Sequence[Path]) -> None:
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
            _remove_uncommitted(job_dir, run_dirs)
        try:
            job_state = _load(job_path)
            if len(job_state["seeds"]) != len(run_dirs):
                raise CheckpointError(
                    f"{job_path} holds {len(job_state['seeds'])} seeds, the config {len(run_dirs)}"
                )
            return job_state, [
                _seed_state(job_path, job_state, d, k, writable) for k, d in enumerate(run_dirs)
            ]
        except (CheckpointError, FileNotFoundError):
            if writable or attempt == 19 or not jobs.is_held(Path(job_dir)):
                raise
            time.sleep(0.05)  # a trainer's commit in flight: read its result
    raise AssertionError("unreachable")


# -- an experiment's state --------------------------------------------------------------------


def seed_checkpoint(exp: Experiment, k: int) -> dict:
    """Seed ``k``'s ``checkpoint.pt``: its agent state, its training distractor parameters and its
    ``evaluations.csv`` as it stands (what a resume checks the file against, and rebuilds it from)."""
    distractors = dict(distractor_transform(exp.train_env).parameters_[k])
    records = {"evaluations_csv": exp.records[k].committed_bytes()}
    return {**exp.agent.seed_state_dict(k), "distractors": {"train": distractors}, "records": records}


def capture(exp: Experiment, frames: int, final: bool = False) -> tuple[dict, list[dict]]:
    """``(job_state, seed_states)`` of the experiment after ``frames`` frames of each seed.
    ``final``: the run stops at this checkpoint (a signal, the end), so no replay row is written
    after it until a resumed run says otherwise (:func:`mark_resumed`)."""
    agent, replay, evaluator = exp.agent, exp.replay, exp.monitor.evaluator
    noise = getattr(agent, "noise", None)
    job = {
        "job_id": exp.job_id,
        "frame": frames,
        "final": final,
        "seeds": [c.seed for c in exp.seed_cfgs],
        "rng": global_rng_state(),
        "exploration": None if noise is None else [g.get_state() for g in noise.generators],
        "replay": None
        if replay is None
        else {
            "len": len(replay),
            "capacity": replay.storage.max_size,
            "writer": replay.writer.state_dict(),
            "sampler": [g.get_state() for g in replay.sampler.generators],
            "kept": replay.storage.kept_state(),
            "checksums": replay.storage.checksum_state(),
            "layout": replay.storage.layout(),
            "ahead": replay.storage.rows_ahead(
                # the most rows a run from here writes before its next checkpoint (a resume may
                # extend the budget: not capped by it)
                rewritable_rows(exp.cfg, False, None, exp.train_env.base_env.max_episode_steps)
            ),
        },
        "envs": {
            "train": resume_state(exp.train_env),
            "eval": None if exp.eval_env is None else env_state(exp.eval_env),
        },
        "evaluator": None
        if evaluator is None
        else {
            "count": evaluator.count,
            "distractors": [g.get_state() for g in evaluator.distractor_generators],
            "start_state": evaluator.start_state,
        },
        "monitor": exp.monitor.state_dict(),
        "wall_time_s": exp.records[0].wall_time,
        "wandb_ids": [lg.experiment.id if isinstance(lg, WandbLogger) else None for lg in exp.loggers],
        "config": OmegaConf.to_yaml(exp.cfg, resolve=True),  # what a resume must match
    }
    return job, [seed_checkpoint(exp, k) for k in range(len(exp.run_dirs))]


def rewritable_rows(cfg: DictConfig, final: bool, budget: int | None, episode_steps: int) -> int:
    """The replay rows the stopped run may have written after its checkpoint, as the checkpoint
    tells: none after a checkpoint the run stopped at (``final``: a signal, the end, and no
    resumed run has started from it since); otherwise an upper bound, the rows a run writes
    between two checkpoints (one per evaluation: every ``eval.interval`` frames, or every
    training episode of at most ``episode_steps`` with the paper's protocol) plus one collector
    batch (written before the frame count moves on). Never more than the stopped run's
    ``budget`` (its ``total_frames`` less the checkpoint's frame)."""
    if final:
        return 0
    interval = cfg.eval.interval
    rows = (episode_steps if interval in (None, "episode") else int(interval)) + episode_steps
    rows += int(cfg.algo.frames_per_batch)
    return rows if budget is None else min(rows, budget)


def save(exp: Experiment, frames: int, final: bool = False) -> None:
    """Commit a checkpoint of the experiment (the replay buffer's pages written since the last
    checkpoint flushed to disk first; its layout, cursor and checksums go into the job state).
    A full disk on the way is a :class:`~absmask_rl.run.jobs.DiskFullError`; the previous
    checkpoint stays committed. A signal meanwhile waits for the commit
    (:func:`~absmask_rl.run.jobs.shielded`)."""
    with jobs.shielded():
        if exp.replay is not None:
            with jobs.disk_full_named(Path(exp.job_dir) / REPLAY_DIR):
                paths = exp.replay.storage.sync()
                jobs.fsync_paths([*paths, *(Path(p).parent for p in paths)])
        write(exp.job_dir, exp.run_dirs, *capture(exp, frames, final))


def mark_resumed(exp: Experiment, job: dict, seeds: list[dict]) -> None:
    """Commit the restored checkpoint again as not final, before the resumed run writes a replay
    row: a crash from here on may have overwritten rows after its cursor, which the next resume
    puts back (the checkpoint's ``ahead`` rows) or leaves out of its check (:func:`rewritable_rows`)."""
    if not job["final"] or exp.replay is None:
        return
    # the files' own keys (schema, job id, seed, frame, digests) are written anew, in place
    with jobs.shielded():
        write(exp.job_dir, exp.run_dirs, {**job, "final": False}, seeds)


def _verify_replay(exp: Experiment, job: dict, budget: int | None) -> None:
    frame, kept_ahead = job["frame"], job["replay"]["ahead"] is not None
    steps = exp.train_env.base_env.max_episode_steps
    storage, window = exp.replay.storage, rewritable_rows(exp.cfg, job["final"] or kept_ahead, budget, steps)
    if window >= storage.max_size:
        log.warning("replay not verified: the stopped run may have rewritten all of it after its checkpoint")
    bad = storage.verify_checksums(window)
    if bad:
        where = "; ".join(f"{Path(f).relative_to(exp.job_dir)} rows {a}-{b - 1}" for f, a, b in bad[:5])
        more = f" (and {len(bad) - 5} more blocks)" if len(bad) > 5 else ""
        raise ReplayCorruptError(
            f"the replay buffer differs from the checkpoint at frame {frame}: {where}{more}; "
            "its transitions cannot be trusted (train the job again, or resume with "
            "replay_check=false to accept them)"
        )


def _unloadable(replay_dir: Path, e: Exception) -> ReplayCorruptError:
    """A replay buffer whose files are gone, cut short, linked or foreign, in one line."""
    return ReplayCorruptError(
        f"the replay buffer in {replay_dir} cannot be loaded ({type(e).__name__}: {e}); "
        "restore it from a copy, or train the job again"
    )


def _restore_replay(exp: Experiment, job: dict, budget: int | None) -> None:
    replay, saved = exp.replay, job["replay"]
    replay_dir = Path(exp.job_dir) / REPLAY_DIR
    if saved["len"] and not (replay_dir / "storage").is_dir():
        raise ReplayCorruptError(
            f"{replay_dir} is missing or incomplete: the checkpoint at frame {job['frame']} needs its "
            f"{saved['len']} transitions; restore it from a copy, or train the job again"
        )
    try:
        if saved["layout"] is not None:
            replay.storage.map_files(saved["layout"], saved["len"])
    except PermissionError:  # an unwritable file: said by run.py in one line
        raise
    except (OSError, ReplayLayoutError) as e:  # a file gone, cut short, linked or foreign
        raise _unloadable(replay_dir, e) from e
    replay.storage.load_kept_state(saved["kept"])
    if replay.storage.initialized:  # a job copied to another disk may hold sparse files: reserve them
        with jobs.disk_full_named(replay_dir):
            replay.storage.reserve()
    if saved["ahead"] is not None and not job["final"]:  # a crashed run may have overwritten them
        try:
            replay.storage.put_back(saved["ahead"])
        except ReplayLayoutError as e:
            raise ReplayCorruptError(f"{Path(exp.job_dir) / JOB_STATE}: {e}") from e
    replay.storage.checksums.load_state_dict(saved["checksums"])
    if exp.cfg.replay_check:
        _verify_replay(exp, job, budget)
    replay.writer.load_state_dict(saved["writer"])
    _load_generators(replay.sampler.generators, saved["sampler"])


def restore(exp: Experiment, job: dict, seeds: list[dict], budget: int | None = None) -> None:
    """Put a checkpoint back into a freshly built experiment (global generators last), the replay
    buffer's files checked against the checkpoint's checksums (``replay_check``) but for the rows
    the stopped run may have written after it (:func:`rewritable_rows`; ``budget``: the frames
    the stopped run had left)."""
    try:
        exp.agent.load_seed_state_dicts(seeds)
    except IncompatibleStateError as e:
        raise CheckpointError(f"{Path(exp.job_dir) / JOB_STATE}: {e}") from e
    if job["exploration"] is not None:
        _load_generators(exp.agent.noise.generators, job["exploration"])
    if exp.replay is not None:
        _restore_replay(exp, job, budget)
    # A reset first initialises lazily built transform state (VecNorm), then everything is overwritten.
    exp.train_env.reset()
    load_env_state(exp.train_env, job["envs"]["train"])
    if exp.eval_env is not None:
        exp.eval_env.reset()
        load_env_state(exp.eval_env, job["envs"]["eval"])
    evaluator = exp.monitor.evaluator
    if evaluator is not None:
        evaluator.count = job["evaluator"]["count"]
        _load_generators(evaluator.distractor_generators, job["evaluator"]["distractors"])
    exp.monitor.load_state_dict(job["monitor"])
    load_global_rng_state(job["rng"])


# -- what a job directory decides -------------------------------------------------------------


@dataclass
class Plan:
    """``completed``: the summaries of a job with nothing left to do; ``job_state`` and
    ``seed_states``: the checkpoint to continue from; both ``None``: start fresh."""

    completed: list[dict] | None = None
    job_state: dict | None = None
    seed_states: list[dict] | None = None
    budget_after_checkpoint: int | None = None  # what the stopped run had left to collect


def _flat(node: object, prefix: str = "") -> dict[str, object]:
    if not isinstance(node, dict):
        return {prefix[:-1]: node}
    return {k: v for key, value in node.items() for k, v in _flat(value, f"{prefix}{key}.").items()}


def config_differences(saved: DictConfig, new: DictConfig) -> list[str]:
    """``key: saved -> new`` for every key that differs, but those that may (``MAY_DIFFER``)."""
    a = _flat(OmegaConf.to_container(saved, resolve=True))
    b = _flat(OmegaConf.to_container(new, resolve=True))
    return [
        f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}"
        for key in sorted(set(a) | set(b))
        if not any(key == k or key.startswith(k + ".") for k in MAY_DIFFER)
        and a.get(key, "<absent>") != b.get(key, "<absent>")
    ]


# What a job writes in its directory and in each seed<s>/ of a seed batch (the loggers', videos,
# evaluate.py's and report.py's outputs included): what overwrite=true removes.
JOB_OUTPUT_FILES = ("config.yaml", JOB_STATE, f"{JOB_STATE}.partial", CHECKPOINT, f"{CHECKPOINT}.partial")
JOB_OUTPUT_FILES += ("summary.json", "evaluations.csv")
JOB_OUTPUT_DIRS = (REPLAY_DIR, "logs", "tensorboard", "wandb", "videos", "evaluate", "report")


def start_over(job_dir: Path) -> None:
    """``overwrite=true``: remove what an earlier job wrote in ``job_dir``, in either layout (a
    single run's files, a seed batch's ``seed<s>/``), before anything of the new run is written, so
    neither a crash nor ``report.py`` can mix them with the new run's. Links are removed
    themselves, never followed; this launch's ``.hydra/``, ``run.log`` and ``trainer.lock`` stay,
    and so does anything the stack does not write."""
    job_dir = Path(job_dir)
    seeds = [d for d in sorted(job_dir.iterdir()) if jobs.SEED_DIR.fullmatch(d.name) and not d.is_symlink()]
    removed = 0
    for place in [job_dir, *(d for d in seeds if d.is_dir())]:
        removed += sum(remove_plain(place / name) for name in JOB_OUTPUT_FILES)
        removed += sum(remove_plain(place / name, tree=True) for name in JOB_OUTPUT_DIRS)
        if place != job_dir and not any(place.iterdir()):
            place.rmdir()
    if removed:
        log.info(
            "overwrite=true: removed the earlier job's outputs (%d files and folders) in %s", removed, job_dir
        )


def _saved_config(path: Path, job_dir: Path) -> DictConfig:
    if not path.exists():
        raise ResumeConfigError(f"resume=true: {path} is missing, so {job_dir} is not this job's")
    try:
        return OmegaConf.load(path)
    except Exception as e:  # cut, or not YAML
        raise ResumeConfigError(
            f"resume=true: {path} is damaged ({type(e).__name__}); restore it from a copy "
            "(each seed's config.yaml is its job's config with its own seed)"
        ) from e


def _compare(compared: Sequence[tuple[object, str, DictConfig, DictConfig]]) -> None:
    """Refuse a resume whose config differs from a saved one (``what`` it was saved as) in a key
    that must not change, every such difference in one line."""
    for what, hint, old, new in compared:
        differ = config_differences(old, new)
        if differ:
            raise ResumeConfigError(
                f"resume=true: the config differs from {what} in "
                + "; ".join(differ)
                + f" ({hint}only resume, replay_check, total_frames and the logging keys may change)"
            )


def plan(cfg: DictConfig, job_dir: Path, run_dirs: Sequence[Path], seed_cfgs: Sequence[DictConfig]) -> Plan:
    """What a run of ``cfg`` in ``job_dir`` does (see the module docstring). A job of another
    schema version is refused first, in one line, before its config is compared."""
    job_path = Path(job_dir) / JOB_STATE
    if not cfg.resume:
        if cfg.overwrite:
            start_over(job_dir)
        elif jobs.holds_job(job_dir):
            raise JobExistsError(jobs.JOB_EXISTS.format(job_dir=job_dir))
        return Plan()
    if not os.path.lexists(job_path):
        committed = [d / CHECKPOINT for d in run_dirs if os.path.lexists(d / CHECKPOINT)]
        if committed:
            raise CheckpointError(
                f"{job_path} is missing beside committed checkpoints ({', '.join(map(str, committed))}): the "
                "job cannot be resumed without it; restore it from a copy, or start over with overwrite=true"
            )
        # Still this job's experiment: a config.yaml written at its start is compared as on a resume.
        saved = [(d / "config.yaml", c) for d, c in zip(run_dirs, seed_cfgs, strict=True)]
        _compare([(p, "", _saved_config(p, job_dir), c) for p, c in saved if p.exists()])
        started = any(p.exists() for p, _ in saved)  # else a sweep's job never started (resume: true)
        said = "has no checkpoint yet (it stopped before its first): from frame 0"
        log.info("resume=true: %s %s", job_dir, said if started else "holds no job yet: starting it")
        return Plan()
    trained = OmegaConf.create(_load(job_path)["config"])  # what the checkpoint was trained with
    saved = [_saved_config(d / "config.yaml", job_dir) for d in run_dirs]
    compared = [
        (d / "config.yaml", "", old, new) for d, old, new in zip(run_dirs, saved, seed_cfgs, strict=True)
    ]
    compared.append((f"the one {job_path} was trained with", "config.yaml edited by hand? ", trained, cfg))
    _compare(compared)
    summaries = [_summary(d / "summary.json") for d in run_dirs]
    job_state, seed_states = load(job_dir, run_dirs)
    replay = job_state["replay"]
    if replay is not None and replay["layout"] is not None:  # before anything is built or rewritten
        try:
            checked_layout(
                replay["layout"],
                Path(job_dir) / REPLAY_DIR / "storage",
                replay["capacity"],
                file_names(STORED_KEYS),
            )
        except (OSError, ReplayLayoutError) as e:
            raise _unloadable(Path(job_dir) / REPLAY_DIR, e) from e
    statuses = [None if s is None else s.get("status") for s in summaries]
    frame = job_state["frame"]
    ended = all(s in ("completed", "diverged") for s in statuses) and frame >= cfg.total_frames
    if ended or all(s == "diverged" for s in statuses):  # every seed diverged: nothing left that trains
        return Plan(completed=summaries)
    if frame > cfg.total_frames:
        raise ResumeConfigError(
            f"resume=true: total_frames={cfg.total_frames} is below the checkpoint's frame {frame}, "
            "so there is nothing to train (a larger total_frames extends the job)"
        )
    budget = max(0, int(saved[0].total_frames) - frame)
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
