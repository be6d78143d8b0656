"""The training entry point: config -> envs + mask + agent -> loop -> run-directory files.

A job trains ``batch_seeds`` seeds ``seed, seed + 1, ...`` of one config in one process, each an
independent experiment with its own run directory: the job directory itself for one seed,
``<job dir>/seed<s>/`` for a batch. Whatever happens in the loop, what was logged stays on disk:
``evaluations.csv`` is written row by row, every evaluation commits a checkpoint of the whole
experiment (:mod:`absmask_rl.run.checkpoint`), and on an error (a NaN loss included) or a signal every
seed's ``summary.json`` records ``status: failed`` or ``interrupted`` before the exception
propagates. ``resume=true`` continues a job from its last checkpoint (:func:`absmask_rl.run.checkpoint.plan`).
"""

from __future__ import annotations

import logging
import secrets
from functools import partial
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv

from absmask_rl.algos import ppo
from absmask_rl.algos.agent import resolve_precision, slow_bf16_warning
from absmask_rl.envs.distractors.family import DistractorFamily
from absmask_rl.envs.env import copy_normalization, make_env, projection_transform
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.evaluation.evaluator import EpisodeRecorder, Evaluator
from absmask_rl.evaluation.sensitivity import StateSample, agent_sensitivity
from absmask_rl.loops.replay import make_replay_buffer
from absmask_rl.methods import Method, MethodContext, make_method
from absmask_rl.modules.networks import compile_counts, compile_networks
from absmask_rl.run import checkpoint, jobs
from absmask_rl.run.checkpoint import Experiment
from absmask_rl.run.config import agent_builder, training_loop
from absmask_rl.run.monitor import TrainingMonitor
from absmask_rl.run.records import (
    RunRecords,
    check_evaluations,
    close_logger,
    make_logger,
    save_config,
    truncate_csv_logs,
)
from absmask_rl.run.seeding import Seeds, derive_seeds, seed_everything

log = logging.getLogger(__name__)


def build_agent(cfg: DictConfig, method: Method, env: TransformedEnv, seeds: list[Seeds]):
    """The ``algo`` group's agent for ``env`` (one network per seed) with ``method`` in front of
    its networks, its seed-batched networks compiled with ``compile=true``
    (:mod:`absmask_rl.modules.networks`). Building changes no process-wide setting: the entry
    points turn on torch's flush of subnormal floats to zero (:func:`flush_subnormals`)."""
    agent = agent_builder(cfg.algo)(cfg, method, env, seeds)
    if cfg.compile:
        roots = list(vars(agent).values())  # the method among them: an nn.Module, its masks within
        n = compile_networks(roots, cfg.compile_mode)
        log.info("compile=true: %d seed-batched networks compiled as they are first called", n)
    return agent


def flush_subnormals() -> None:
    """Turn on torch's flush of subnormal floats to zero, for the whole process: what ``run.py``
    and ``evaluate.py`` do before they build an agent (a process setting, so the entry points make
    it, never a build or an import). A group-lasso column shrunk towards zero, or the Adam moments
    of a unit whose gradient stopped, pass through subnormal values, and on x86 a kernel that
    meets them falls back to microcode: on an Intel Xeon (AVX-512) a [256, 256] matmul with 45%
    subnormal weights ran over 200x slower, a group-lasso job 4x slower. Only values below
    1.2e-38 become 0; the batch-invariance references were recorded with it on."""
    torch.set_flush_denormal(True)


def batch_seeds(cfg: DictConfig) -> list[int]:
    """The seeds a job trains: ``seed, seed + 1, ..., seed + batch_seeds - 1``."""
    return [cfg.seed + k for k in range(cfg.batch_seeds)]


def seed_run_dirs(cfg: DictConfig, job_dir: Path) -> list[Path]:
    """Each seed's run directory: the job directory for one seed, ``seed<s>/`` in it for a batch."""
    if cfg.batch_seeds == 1:
        return [Path(job_dir)]
    return [Path(job_dir) / f"seed{s}" for s in batch_seeds(cfg)]


def seed_config(cfg: DictConfig, seed: int) -> DictConfig:
    """The job's config with ``seed`` set to one seed of the batch (saved in its run directory)."""
    out = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    out.seed = seed
    return out


def build_envs(
    cfg: DictConfig, seeds: list[Seeds], eval_distractor_generators: list[torch.Generator]
) -> tuple[TransformedEnv, TransformedEnv | None]:
    """Training env (one DMC env per seed) and, with ``eval.source=eval_env``, the evaluation env
    (``eval.episodes`` envs per seed in lockstep, each seed's distractor parameters drawn from its
    ``eval_distractor_generators`` entry, which the evaluator keeps drawing from when it
    re-samples). The ``distractors`` group's family decides the kinds; both envs of a seed share
    its ``world`` stream (a projection, the recorded task inputs of ``marginal``)."""
    task = TaskSpec.from_config(OmegaConf.to_container(cfg.task, resolve=True))
    d = cfg.distractors
    family = DistractorFamily.from_config(OmegaConf.to_container(d, resolve=True))
    on_policy = cfg.algo.family == "on_policy"

    def env(which: str, distractors: list[torch.Generator], **options) -> TransformedEnv:
        """``which``'s (``train``, ``eval``) env: its seeds, distractor parameters and noise."""
        return make_env(
            task,
            d.n_controllable,
            d.n_uncontrollable,
            [getattr(s, f"{which}_env") for s in seeds],
            distractors,
            [s.generator(f"{which}_noise") for s in seeds],
            family,
            world_generators=[s.generator("world") for s in seeds],
            **options,
            **(ppo.env_options(cfg.algo, evaluation=which == "eval") if on_policy else {}),
        )

    train_env = env("train", [s.generator("train_distractors") for s in seeds], resumable=True)
    if cfg.eval.source != "eval_env":
        return train_env, None
    eval_env = env("eval", eval_distractor_generators, envs_per_seed=cfg.eval.episodes)
    return train_env, eval_env


def build_evaluator(
    cfg: DictConfig,
    train_env: TransformedEnv,
    eval_env: TransformedEnv | None,
    eval_distractor_generators: list[torch.Generator],
) -> Evaluator | None:
    """The ``eval`` group's evaluator on ``eval_env`` (``None`` without one). PPO's evaluation env
    normalises observations with the training env's statistics, copied before every evaluation.
    ``eval.video``: each seed's first episode of every evaluation is recorded."""
    if eval_env is None:
        return None
    sync = partial(copy_normalization, train_env, eval_env) if cfg.algo.family == "on_policy" else None
    e, generators = cfg.eval, eval_distractor_generators
    steps = e.max_steps or eval_env.base_env.max_episode_steps  # null: the task's episode length
    evaluator = Evaluator(eval_env, generators, e.resample_distractors, steps, cfg.device, sync)
    if e.video:  # each seed's first evaluation episode
        first = [k * e.episodes for k in range(len(generators))]
        evaluator.recorder = EpisodeRecorder(eval_env, first, e.video_every, e.video_height, e.video_width)
    return evaluator


def build_method(cfg: DictConfig, n_inputs: int, seeds: list[Seeds]) -> Method:
    """The run's method (the ``mask`` group's, or the ``aux`` group's baseline) for ``n_inputs``
    inputs, one row of gates (or masker) per seed (:func:`absmask_rl.methods.make_method`)."""
    context = MethodContext(
        n_inputs, len(seeds), cfg.device, cfg.algo.name, [s.generator("masker") for s in seeds]
    )
    return make_method(cfg, context)


def build_experiment(cfg: DictConfig, job_dir: Path, resumed: dict | None = None) -> Experiment:
    """Seed, save each seed's resolved config, and build envs, masks, agents, replay, loggers and
    records. ``resumed``: the job state of the checkpoint a resumed run continues from (its records
    keep their rows up to it, its loggers continue; the caller restores the rest)."""
    job_dir = Path(job_dir)
    run_dirs = seed_run_dirs(cfg, job_dir)
    seed_values = batch_seeds(cfg)
    seed_cfgs = [seed_config(cfg, s) for s in seed_values]
    for run_dir, seed_cfg in zip(run_dirs, seed_cfgs, strict=True):
        run_dir.mkdir(parents=True, exist_ok=True)
        save_config(seed_cfg, run_dir)
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    seeds = [derive_seeds(s) for s in seed_values]
    seed_everything(seeds[0])  # for libraries that draw globally; no training draw does
    eval_distractors = [s.generator("eval_distractors") for s in seeds]
    train_env, eval_env = build_envs(cfg, seeds, eval_distractors)
    labels = train_env.input_labels
    method = build_method(cfg, len(labels), seeds)
    agent = build_agent(cfg, method, train_env, seeds)
    replay = None
    if cfg.algo.family == "off_policy":
        capacity = None if resumed is None else resumed["replay"]["capacity"]
        replay = make_replay_buffer(
            cfg.algo,
            cfg.total_frames,
            [s.generator("replay") for s in seeds],
            job_dir / checkpoint.REPLAY_DIR,
            fresh=resumed is None,
            capacity=capacity,
        )
    evaluator = build_evaluator(cfg, train_env, eval_env, eval_distractors)
    frame = None if resumed is None else resumed["frame"]
    wall = 0.0 if resumed is None else resumed["wall_time_s"]
    gates, spreads = method.scores("train")  # their names: every gate or score, the spreads'
    records = [
        RunRecords(
            d,
            labels,
            list(gates),
            seed=s,
            spread_names=list(spreads),
            resume_frame=frame,
            wall_time_s=wall,
        )
        for d, s in zip(run_dirs, seed_values, strict=True)
    ]
    wandb_ids = [None] * len(seeds) if resumed is None else resumed["wandb_ids"]
    loggers = []
    for c, d, wandb_id in zip(seed_cfgs, run_dirs, wandb_ids, strict=True):
        if frame is not None:
            truncate_csv_logs(d, frame)
        name = f"{cfg.algo.name}-{cfg.task.name}-{cfg.mask.mode}-seed{c.seed}"
        loggers.append(
            make_logger(c, d, exp_name=name, batch=len(seeds), wandb_id=wandb_id, resume_frame=frame)
        )
    monitor = TrainingMonitor(cfg, agent, method, labels, evaluator, records, loggers)
    exp = Experiment(
        cfg,
        job_dir,
        secrets.token_hex(8) if resumed is None else resumed["job_id"],
        run_dirs,
        seed_cfgs,
        seeds,
        train_env,
        eval_env,
        method,
        agent,
        replay,
        records,
        loggers,
        monitor,
    )
    monitor.checkpoint = partial(checkpoint.save, exp)
    return exp


def run_experiment(exp: Experiment) -> list[dict]:
    """Train, checkpoint and summarise every seed; on a signal, checkpoint and summarise as
    interrupted; on any other error, summarise as failed; then re-raise. Returns each seed's
    ``summary.json`` content. The signal handlers stay installed until the last checkpoint and
    summaries are committed, and a signal during a commit waits for it
    (:func:`~absmask_rl.run.jobs.shielded`)."""
    with jobs.handling_signals():
        try:
            return _run_and_summarise(exp)
        finally:
            with jobs.shielded():  # files and loggers closed whatever arrives meanwhile
                if exp.cfg.compile:
                    log.info(
                        "torch.compile: %(graphs)d graphs compiled, %(recompiles)d recompiles, "
                        "%(graph_breaks)d graph breaks",
                        compile_counts(),
                    )
                close_experiment(exp)


def _run_and_summarise(exp: Experiment) -> list[dict]:
    try:
        training_loop(exp.cfg.algo)(exp.cfg, exp.train_env, exp.agent, exp.monitor, exp.replay)
        checkpoint.save(exp, exp.monitor.frames, final=True)
        return _summarise(exp, "completed", sensitivity=final_probe(exp))
    except jobs.Interrupted as e:
        with jobs.shielded():  # from the line on: a further signal waits for the checkpoint and summaries
            log.info("%s at frame %d: committing the checkpoint", e, exp.monitor.frames)
            checkpoint.save(exp, exp.monitor.frames, final=True)
            _summarise(exp, "interrupted", str(e))
        log.warning(
            "%s at frame %d: checkpoint written in %s (run.py prints the command that resumes it)",
            e,
            exp.monitor.frames,
            exp.job_dir,
        )
        raise
    except BaseException as e:
        full = jobs.as_disk_full(e, exp.job_dir)
        status, error = "interrupted" if isinstance(e, KeyboardInterrupt) else "failed", full or e
        # a full disk: the previous summary.json (if any) stays as it was, said in the log
        _summarise(exp, status, f"{type(error).__name__}: {error}", failing=True)
        log.error(
            "run %s at frame %d: %s (what was logged is kept in %s)",
            status,
            exp.monitor.frames,
            error,
            exp.job_dir,
        )
        if full is not None and full is not e:
            raise full from e
        raise


def final_probe(exp: Experiment, stride: int = 10) -> list[dict | None]:
    """Each seed's input sensitivity (:mod:`absmask_rl.evaluation.sensitivity`) on the states of
    one more evaluation after the last checkpoint (so a resumed or extended run is unchanged by
    it); ``None`` per seed without an evaluation env (``eval.source=training_episodes``: ``evaluate.py
    --probe`` measures it) or with ``eval.probe=false``."""
    evaluator = exp.monitor.evaluator
    if evaluator is None or not exp.cfg.eval.probe:
        return [None] * len(exp.seeds)
    sample, recorder, evaluator.recorder = StateSample(stride), evaluator.recorder, None  # no video
    try:
        evaluator(exp.monitor.policy, observe=sample)
    finally:
        evaluator.recorder = recorder
    generators = [s.generator("probe") for s in exp.seeds]  # on the CPU, as the live mask
    projection = projection_transform(exp.eval_env)
    return agent_sensitivity(
        exp.monitor.policy,
        exp.agent.loss,
        sample,
        exp.eval_env.source_labels,
        generators,
        *(() if projection is None else (projection.unmix, projection.mix)),
    )


def _summarise(
    exp: Experiment,
    status: str,
    error: str | None = None,
    failing: bool = False,
    sensitivity: list[dict | None] | None = None,
) -> list[dict]:
    """Every seed's ``summary.json`` (a seed that diverged says so whatever became of the job),
    committed whatever signal arrives meanwhile; ``failing``: a summary that cannot be written
    is a warning, not a second error; ``sensitivity``: each seed's :func:`final_probe`."""
    summaries = []
    sensitivity = sensitivity or [None] * len(exp.records)
    with jobs.shielded():
        for k, (records, seed_cfg) in enumerate(zip(exp.records, exp.seed_cfgs, strict=True)):
            diverged = exp.agent.health.seed_state(k)  # frame and losses; None: the seed trains on
            try:
                summaries.append(
                    records.write_summary(
                        seed_cfg, exp.monitor.frames, status, error, diverged, sensitivity[k]
                    )
                )
            except OSError as w:
                if not failing:
                    raise
                log.warning("could not write %s's summary: %s", records.run_dir, w)
    return summaries


def close_experiment(exp: Experiment) -> None:
    """Close the progress bar, the records, loggers and envs of ``exp`` (after its run, or when
    restoring its checkpoint failed)."""
    exp.monitor.bar.close()
    for records in exp.records:
        records.close()
    for logger in exp.loggers:
        close_logger(logger)
    exp.train_env.close()
    if exp.eval_env is not None:
        exp.eval_env.close()


def startup_line(cfg: DictConfig, job_dir: Path) -> str:
    """What this run is, in one line, before anything else prints (a logger's banner included)."""
    seeds = batch_seeds(cfg)
    d = cfg.distractors
    logger = cfg.logger.backend
    if logger == "wandb" and cfg.logger.mode == "offline":
        logger = "wandb offline (no account needed: runs in <run dir>/wandb, `wandb sync` uploads them)"
    return (
        f"{job_dir}: {cfg.algo.name} on {cfg.task.name}, mask={cfg.mask.mode}, "
        + (
            f"distractors={d.family} ({d.n_controllable} controllable + "
            f"{d.n_uncontrollable} uncontrollable), "
            if d.n_controllable or d.n_uncontrollable
            else "no distractors, "
        )
        + f"seed{'s' if len(seeds) > 1 else ''} "
        f"{', '.join(map(str, seeds))}, {cfg.total_frames} frames, device {cfg.device}, "
        f"precision {cfg.precision}, logger {logger}" + (", resuming" if cfg.resume else "")
    )


def train(cfg: DictConfig, job_dir: Path) -> list[dict]:
    """Train every seed of the job as configured (or, with ``resume=true``, continue it from its
    last checkpoint); returns each seed's ``summary.json`` content. The job directory's trainer
    lock is held throughout (:func:`absmask_rl.run.jobs.hold`): a second trainer of the same directory
    stops with :class:`~absmask_rl.run.jobs.JobLockedError` before reading or writing anything."""
    # Before it is compared or saved; PPO's update has no bf16 path (config.validate).
    on_policy = cfg.algo.family == "on_policy"
    cfg.precision = "fp32" if on_policy else resolve_precision(cfg.precision, cfg.device)
    with jobs.hold(job_dir):  # a second trainer writes nothing, not even a log line
        log.info(startup_line(cfg, Path(job_dir)))
        warning = slow_bf16_warning(cfg.precision, cfg.device)
        if warning is not None:
            log.warning(warning)
        run_dirs = seed_run_dirs(cfg, job_dir)
        linked = jobs.link_error(Path(job_dir))
        if linked is not None:
            raise checkpoint.CheckpointError(linked)
        plan = checkpoint.plan(cfg, Path(job_dir), run_dirs, [seed_config(cfg, s) for s in batch_seeds(cfg)])
        if plan.completed is not None:
            frames = max((s.get("frames", 0) for s in plan.completed if s), default=0)
            log.info(
                "%s: every seed has ended (completed or diverged; %d frames); nothing to do with "
                "total_frames=%d (a larger total_frames extends it)",
                job_dir,
                frames,
                cfg.total_frames,
            )
            return plan.completed
        if plan.job_state is not None:  # before a record is rewritten: is it the checkpoint's?
            for run_dir, state in zip(run_dirs, plan.seed_states, strict=True):
                done = check_evaluations(run_dir, state["records"]["evaluations_csv"])
                if done is not None:
                    log.warning(done)
        exp = build_experiment(cfg, job_dir, resumed=plan.job_state)
        if plan.job_state is not None:
            try:
                checkpoint.restore(exp, plan.job_state, plan.seed_states, plan.budget_after_checkpoint)
                checkpoint.mark_resumed(exp, plan.job_state, plan.seed_states)
            except BaseException:
                close_experiment(exp)
                raise
            log.info("resumed %s at frame %d", job_dir, plan.job_state["frame"])
        return run_experiment(exp)
