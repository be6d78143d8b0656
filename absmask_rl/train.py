"""The training entry point: config -> envs + mask + agent -> loop -> run-directory files.

A job trains ``batch_seeds`` seeds ``seed, seed + 1, ...`` of one config in one process, each an
independent experiment with its own run directory: the job directory itself for one seed,
``<job dir>/seed<s>/`` for a batch. Whatever happens in the loop, what was logged stays on disk:
``evaluations.csv`` is written row by row, and on an error (a NaN loss included) every seed's
``summary.json`` records ``status: failed`` and the message before the exception propagates.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv
from torchrl.record.loggers import Logger

from absmask_rl.algos import ppo
from absmask_rl.algos.ppo import PPOAgent, make_ppo
from absmask_rl.algos.precision import Precision
from absmask_rl.algos.sac import SACAgent, make_sac
from absmask_rl.algos.td3 import TD3Agent, make_td3
from absmask_rl.envs.distractors import DistractorRanges
from absmask_rl.envs.dmc import TaskSpec, distractor_transform, make_env
from absmask_rl.envs.normalization import copy_normalization
from absmask_rl.evaluation import Evaluator
from absmask_rl.loggers import close_logger, make_logger
from absmask_rl.loops.off_policy import train_off_policy
from absmask_rl.loops.on_policy import train_on_policy
from absmask_rl.modules.mask import MaskRouting, make_mask_routing
from absmask_rl.modules.seed_noise import SeedNoise
from absmask_rl.monitor import TrainingMonitor
from absmask_rl.records import RunRecords, save_config
from absmask_rl.seeding import Seeds, derive_seeds, seed_everything

log = logging.getLogger(__name__)


def _off_policy_agent(make):
    def build(cfg: DictConfig, masks: MaskRouting, env: TransformedEnv, seeds: list[Seeds]):
        device = cfg.device
        init = [s.generator("init") for s in seeds]
        noise = SeedNoise([s.generator("exploration", device) for s in seeds])
        precision = Precision(cfg.precision, torch.device(device).type)
        return make(cfg.algo, masks, env, device, init, noise, precision)

    return build


AGENTS = {
    "sac": _off_policy_agent(make_sac),
    "td3": _off_policy_agent(make_td3),
    "ppo": lambda cfg, masks, env, seeds: make_ppo(cfg.algo, masks, env, cfg.device, cfg.total_frames),
}
LOOPS = {"off_policy": train_off_policy, "on_policy": train_on_policy}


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
    re-samples)."""
    task = TaskSpec(cfg.task.domain, cfg.task.task, cfg.task.velocity_scale)
    d = cfg.distractors
    ranges = DistractorRanges(
        weight_low=d.weight_low,
        weight_high=d.weight_high,
        bias_low=d.bias_low,
        bias_high=d.bias_high,
        mean_low=d.mean_low,
        mean_high=d.mean_high,
        delta=d.delta,
    )
    counts = (d.n_controllable, d.n_uncontrollable)
    on_policy = cfg.algo.family == "on_policy"
    train_env = make_env(
        task,
        *counts,
        [s.train_env for s in seeds],
        [s.generator("train_distractors") for s in seeds],
        [s.generator("train_noise") for s in seeds],
        ranges,
        **(ppo.env_options(cfg.algo) if on_policy else {}),
    )
    if cfg.eval.source != "eval_env":
        return train_env, None
    eval_env = make_env(
        task,
        *counts,
        [s.eval_env for s in seeds],
        eval_distractor_generators,
        [s.generator("eval_noise") for s in seeds],
        ranges,
        envs_per_seed=cfg.eval.episodes,
        **(ppo.env_options(cfg.algo, evaluation=True) if on_policy else {}),
    )
    return train_env, eval_env


@dataclass
class Experiment:
    """Everything one job is made of, built from the config before any step is taken."""

    cfg: DictConfig
    run_dirs: list[Path]
    seed_cfgs: list[DictConfig]
    seeds: list[Seeds]
    train_env: TransformedEnv
    eval_env: TransformedEnv | None
    masks: MaskRouting
    agent: SACAgent | TD3Agent | PPOAgent
    records: list[RunRecords]
    loggers: list[Logger | None]
    monitor: TrainingMonitor

    @property
    def run_dir(self) -> Path:
        """The first seed's run directory (the only one for ``batch_seeds=1``)."""
        return self.run_dirs[0]


def build_experiment(cfg: DictConfig, job_dir: Path) -> Experiment:
    """Seed, save each seed's resolved config, and build envs, masks, agents, loggers and records."""
    run_dirs = seed_run_dirs(cfg, job_dir)
    seed_values = batch_seeds(cfg)
    seed_cfgs = [seed_config(cfg, s) for s in seed_values]
    for run_dir, seed_cfg in zip(run_dirs, seed_cfgs, strict=True):
        run_dir.mkdir(parents=True, exist_ok=True)
        save_config(seed_cfg, run_dir)
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    seeds = [derive_seeds(s) for s in seed_values]
    seed_everything(seeds[0])  # the global streams: TD3Loss's smoothing noise, PPO
    eval_distractors = [s.generator("eval_distractors") for s in seeds]
    train_env, eval_env = build_envs(cfg, seeds, eval_distractors)
    labels = train_env.input_labels
    m = cfg.mask
    masks = make_mask_routing(
        m.mode,
        len(labels),
        m.get("temperature", 1.0),
        m.get("init", 0.0),
        m.get("lr"),
        cfg.device,
        n_seeds=len(seeds),
    )
    agent = AGENTS[cfg.algo.name](cfg, masks, train_env, seeds)
    evaluator = None
    if eval_env is not None:
        # PPO's evaluation env normalises observations with the training statistics.
        sync = partial(copy_normalization, train_env, eval_env) if cfg.algo.family == "on_policy" else None
        e = cfg.eval
        evaluator = Evaluator(
            eval_env, eval_distractors, e.resample_distractors, e.max_steps, cfg.device, before_each=sync
        )
    records = [
        RunRecords(d, labels, list(masks.masks), seed=s) for d, s in zip(run_dirs, seed_values, strict=True)
    ]
    loggers = [
        make_logger(
            c, d, exp_name=f"{cfg.algo.name}-{cfg.task.name}-{cfg.mask.mode}-seed{c.seed}", batch=len(seeds)
        )
        for c, d in zip(seed_cfgs, run_dirs, strict=True)
    ]
    evaluated = agent.policy if cfg.algo.family == "on_policy" else agent.actor
    monitor = TrainingMonitor(
        cfg,
        evaluated,
        masks,
        labels,
        evaluator,
        records,
        loggers,
        checkpoint=partial(seed_checkpoint, agent, train_env),
    )
    return Experiment(
        cfg, run_dirs, seed_cfgs, seeds, train_env, eval_env, masks, agent, records, loggers, monitor
    )


def seed_checkpoint(agent: SACAgent | TD3Agent | PPOAgent, train_env: TransformedEnv, k: int) -> dict:
    """What seed ``k``'s ``checkpoint.pt`` holds: its agent state and its training distractors."""
    p = distractor_transform(train_env).parameters_[k]
    distractors = {"weight": p.weight, "bias": p.bias, "mean": p.mean, "delta": p.delta}
    return {**agent.seed_state_dict(k), "distractors": {"train": distractors}}


def run_experiment(exp: Experiment) -> list[dict]:
    """Train, checkpoint and summarise every seed; on any error, summarise each as failed and
    re-raise. Returns each seed's ``summary.json`` content."""
    try:
        LOOPS[exp.cfg.algo.family](exp.cfg, exp.train_env, exp.agent, exp.monitor, exp.seeds)
        frames = exp.monitor.frames
        summaries = []
        for k, (records, seed_cfg) in enumerate(zip(exp.records, exp.seed_cfgs, strict=True)):
            records.save_checkpoint({**seed_checkpoint(exp.agent, exp.train_env, k), "frame": frames})
            summaries.append(records.write_summary(seed_cfg, frames, status="completed"))
        return summaries
    except BaseException as e:
        frames = exp.monitor.frames
        for records, seed_cfg in zip(exp.records, exp.seed_cfgs, strict=True):
            records.write_summary(seed_cfg, frames, status="failed", error=f"{type(e).__name__}: {e}")
        log.error("run failed at frame %d: %s (what was logged is kept in %s)", frames, e, exp.run_dirs[0])
        raise
    finally:
        exp.monitor.bar.close()
        for records in exp.records:
            records.close()
        for logger in exp.loggers:
            close_logger(logger)
        exp.train_env.close()
        if exp.eval_env is not None:
            exp.eval_env.close()


def train(cfg: DictConfig, job_dir: Path) -> list[dict]:
    """Train every seed of the job as configured; returns each seed's ``summary.json`` content."""
    return run_experiment(build_experiment(cfg, job_dir))
