"""Read a whole experiment's state out of a built :class:`~absmask_rl.run.experiment.Experiment`, and put a
checkpoint's state back into a freshly built one (the contents of :mod:`absmask_rl.run.checkpoint`'s
files).

Restoring order matters: the agent, envs, replay, evaluator and monitor first, the global random
generators last, since building and loading may draw from them. A resumed run then builds its
collector, whose first reset replays the reset of the interrupted episode, and which re-steps that
episode's actions up to the checkpoint (see :mod:`absmask_rl.envs.snapshot`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from torchrl.record.loggers import WandbLogger

from absmask_rl.algos.seed_state import IncompatibleStateError
from absmask_rl.envs.dmc import distractor_transform
from absmask_rl.envs.snapshot import ResetSnapshot, env_state, load_env_state
from absmask_rl.run import checkpoint

if TYPE_CHECKING:
    from absmask_rl.run.experiment import Experiment


def seed_checkpoint(exp: Experiment, k: int) -> dict:
    """Seed ``k``'s ``checkpoint.pt``: its agent state and its training distractor parameters."""
    p = distractor_transform(exp.train_env).parameters_[k]
    distractors = {"weight": p.weight, "bias": p.bias, "mean": p.mean, "delta": p.delta}
    return {**exp.agent.seed_state_dict(k), "distractors": {"train": distractors}}


def _snapshot(exp: Experiment) -> ResetSnapshot:
    return next(t for t in exp.train_env.transform if isinstance(t, ResetSnapshot))


def capture(exp: Experiment, frames: int) -> tuple[dict, list[dict]]:
    """``(job_state, seed_states)`` of the experiment after ``frames`` frames of each seed."""
    agent, replay, evaluator = exp.agent, exp.replay, exp.monitor.evaluator
    noise = getattr(agent, "noise", None)
    job = {
        "frame": frames,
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
        },
        "envs": {
            "train": _snapshot(exp).resume_state(),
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
    return job, [seed_checkpoint(exp, k) for k in range(len(exp.run_dirs))]


def save(exp: Experiment, frames: int) -> None:
    """Commit a checkpoint of the experiment (the replay's metadata first, a few KB, and the
    buffer's pages written since the last checkpoint flushed to disk)."""
    if exp.replay is not None:
        replay_dir = Path(exp.job_dir) / checkpoint.REPLAY_DIR
        exp.replay.dumps(replay_dir)
        checkpoint.sync_files(replay_dir)
    job, seeds = capture(exp, frames)
    checkpoint.save(exp.job_dir, exp.run_dirs, job, seeds)


def restore(exp: Experiment, job: dict, seeds: list[dict]) -> None:
    """Put a checkpoint back into a freshly built experiment (global generators last)."""
    try:
        exp.agent.load_seed_state_dicts(seeds)
    except IncompatibleStateError as e:
        raise checkpoint.CheckpointError(f"{Path(exp.job_dir) / checkpoint.JOB_STATE}: {e}") from e
    if job["exploration"] is not None:
        checkpoint.load_generator_states(exp.agent.noise.generators, job["exploration"])
    if exp.replay is not None:
        replay, saved = exp.replay, job["replay"]
        replay.loads(Path(exp.job_dir) / checkpoint.REPLAY_DIR)
        if len(replay) != saved["len"]:  # the metadata was written for a commit that never happened
            replay.storage._len = saved["len"]
        replay.storage.load_kept_state(saved["kept"])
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
