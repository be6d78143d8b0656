"""Read a whole experiment's state out of a built :class:`~absmask_rl.run.experiment.Experiment`, and put a
checkpoint's state back into a freshly built one (the contents of :mod:`absmask_rl.run.checkpoint`'s
files).

Restoring order matters: the agent, envs, replay, evaluator and monitor first, the global random
generators last, since building and loading may draw from them. A resumed run then builds its
collector, whose first reset replays the reset of the interrupted episode, and which re-steps that
episode's actions up to the checkpoint (see :mod:`absmask_rl.envs.snapshot`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import WandbLogger

from absmask_rl.algos.agent import IncompatibleStateError
from absmask_rl.envs.dmc import distractor_transform
from absmask_rl.envs.snapshot import env_state, load_env_state, resume_state
from absmask_rl.loops.replay import ReplayLayoutError
from absmask_rl.run import atomic, checkpoint, interrupts

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from absmask_rl.run.experiment import Experiment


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
        "rng": checkpoint.global_rng_state(),
        "exploration": None if noise is None else checkpoint.generator_states(noise.generators),
        "replay": None
        if replay is None
        else {
            "len": len(replay),
            "capacity": replay.storage.max_size,
            "writer": replay.writer.state_dict(),
            "sampler": checkpoint.generator_states(replay.sampler.generators),
            "kept": replay.storage.kept_state(),
            "checksums": replay.storage.checksum_state(),
            "layout": replay.storage.layout(),
            "ahead": replay.storage.rows_ahead(_rows_until_next(exp)),
        },
        "envs": {
            "train": resume_state(exp.train_env),
            "eval": None if exp.eval_env is None else env_state(exp.eval_env),
        },
        "evaluator": None
        if evaluator is None
        else {
            "count": evaluator.count,
            "distractors": checkpoint.generator_states(evaluator.distractor_generators),
            "start_state": evaluator.start_state,
        },
        "monitor": exp.monitor.state_dict(),
        "wall_time_s": exp.records[0].wall_time,
        "wandb_ids": [lg.experiment.id if isinstance(lg, WandbLogger) else None for lg in exp.loggers],
    }
    job["config"] = OmegaConf.to_yaml(exp.cfg, resolve=True)  # what a resume must match
    return job, [seed_checkpoint(exp, k) for k in range(len(exp.run_dirs))]


def rewritable_rows(
    cfg: DictConfig, final: bool, budget: int | None = None, episode_steps: int = 1000
) -> int:
    """The replay rows the stopped run may have written after its checkpoint, as the checkpoint
    tells: none after a checkpoint the run stopped at (``final``: a signal, the end, and no
    resumed run has started from it since); otherwise an upper bound, the rows a run writes
    between two checkpoints (one per evaluation: every ``eval.interval`` frames, or every
    training episode of at most ``episode_steps`` with the paper's protocol) plus one collector
    batch (written before the frame count moves on). Never more than the stopped run's
    ``budget`` (its ``total_frames`` less the checkpoint's frame)."""
    if final:
        return 0
    batch = int(cfg.algo.get("frames_per_batch", 1))
    interval = cfg.eval.get("interval")
    rows = (episode_steps if interval in (None, "episode") else int(interval)) + batch + episode_steps
    return rows if budget is None else min(rows, budget)


def _rows_until_next(exp: Experiment) -> int:
    """The most rows a run from this checkpoint writes before its next one (not capped by this
    run's budget: a resume may extend it)."""
    return rewritable_rows(exp.cfg, False, None, exp.train_env.base_env.max_episode_steps)


def save(exp: Experiment, frames: int, final: bool = False) -> None:
    """Commit a checkpoint of the experiment (the replay buffer's pages written since the last
    checkpoint flushed to disk first; its layout, cursor and checksums go into the job state).
    A full disk on the way is a :class:`~absmask_rl.run.atomic.DiskFullError`; the previous
    checkpoint stays committed. A signal meanwhile waits for the commit
    (:func:`~absmask_rl.run.interrupts.shielded`)."""
    with interrupts.shielded():
        _save(exp, frames, final)


def _save(exp: Experiment, frames: int, final: bool) -> None:
    if exp.replay is not None:
        try:
            checkpoint.sync_files(exp.replay.storage.sync())
        except Exception as e:
            full = atomic.as_disk_full(e, Path(exp.job_dir) / checkpoint.REPLAY_DIR)
            if full is not None:
                raise full from e
            raise
    job, seeds = capture(exp, frames, final)
    checkpoint.save(exp.job_dir, exp.run_dirs, job, seeds)


def mark_resumed(exp: Experiment, job: dict, seeds: list[dict]) -> None:
    """Commit the restored checkpoint again as not final, before the resumed run writes a replay
    row: a crash from here on may have overwritten rows after its cursor, which the next resume
    puts back (the checkpoint's ``ahead`` rows) or leaves out of its check (:func:`rewritable_rows`)."""
    if not job["final"] or exp.replay is None:
        return
    state = {k: v for k, v in job.items() if k not in ("schema_version", "checkpoints")}
    own = ("schema_version", "job_id", "seed", "frame")
    with interrupts.shielded():
        checkpoint.save(
            exp.job_dir,
            exp.run_dirs,
            {**state, "final": False},
            [{k: v for k, v in s.items() if k not in own} for s in seeds],
        )


class ReplayCorruptError(checkpoint.CheckpointError):
    """The replay buffer's files differ from what the checkpoint committed."""


def _reserve_replay(exp: Experiment) -> None:
    """A job copied to another disk may hold sparse files: reserve their blocks again."""
    if not exp.replay.storage.initialized:
        return
    try:
        exp.replay.storage.reserve()
    except OSError as e:
        full = atomic.as_disk_full(e, Path(exp.job_dir) / checkpoint.REPLAY_DIR)
        if full is not None:
            raise full from e
        raise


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


def restore(exp: Experiment, job: dict, seeds: list[dict], budget: int | None = None) -> None:
    """Put a checkpoint back into a freshly built experiment (global generators last), the replay
    buffer's files checked against the checkpoint's checksums (``replay_check``) but for the rows
    the stopped run may have written after it (:func:`rewritable_rows`; ``budget``: the frames
    the stopped run had left)."""
    try:
        exp.agent.load_seed_state_dicts(seeds)
    except IncompatibleStateError as e:
        raise checkpoint.CheckpointError(f"{Path(exp.job_dir) / checkpoint.JOB_STATE}: {e}") from e
    if job["exploration"] is not None:
        checkpoint.load_generator_states(exp.agent.noise.generators, job["exploration"])
    if exp.replay is not None:
        replay, saved = exp.replay, job["replay"]
        replay_dir = Path(exp.job_dir) / checkpoint.REPLAY_DIR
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
            raise ReplayCorruptError(
                f"the replay buffer in {replay_dir} cannot be loaded ({type(e).__name__}: {e}); "
                "restore it from a copy, or train the job again"
            ) from e
        replay.storage.load_kept_state(saved["kept"])
        _reserve_replay(exp)
        if saved["ahead"] is not None and not job["final"]:  # a crashed run may have overwritten them
            try:
                replay.storage.put_back(saved["ahead"])
            except ReplayLayoutError as e:
                raise ReplayCorruptError(f"{Path(exp.job_dir) / checkpoint.JOB_STATE}: {e}") from e
        replay.storage.checksums.load_state_dict(saved["checksums"])
        if exp.cfg.get("replay_check", True):
            _verify_replay(exp, job, budget)
        replay.writer.load_state_dict(saved["writer"])
        checkpoint.load_generator_states(replay.sampler.generators, saved["sampler"])
    # A reset first initialises lazily built transform state (VecNorm), then everything is overwritten.
    exp.train_env.reset()
    load_env_state(exp.train_env, job["envs"]["train"])
    if exp.eval_env is not None:
        exp.eval_env.reset()
        load_env_state(exp.eval_env, job["envs"]["eval"])
    evaluator = exp.monitor.evaluator
    if evaluator is not None:
        evaluator.count = job["evaluator"]["count"]
        checkpoint.load_generator_states(evaluator.distractor_generators, job["evaluator"]["distractors"])
    exp.monitor.load_state_dict(job["monitor"])
    checkpoint.load_global_rng_state(job["rng"])
