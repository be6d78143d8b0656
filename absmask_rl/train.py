"""The training entry point: config -> envs + mask + agent -> loop -> run-directory files.

Whatever happens in the loop, what was logged stays on disk: ``evaluations.csv`` is written row by
row, and on an error (a NaN loss included) ``summary.json`` records ``status: failed`` and the
message before the exception propagates.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from omegaconf import DictConfig
from torchrl.envs import TransformedEnv
from torchrl.record.loggers import Logger

from absmask_rl.algos import ppo
from absmask_rl.algos.ppo import PPOAgent, make_ppo
from absmask_rl.algos.sac import SACAgent, make_sac
from absmask_rl.algos.td3 import TD3Agent, make_td3
from absmask_rl.envs.distractors import DistractorRanges
from absmask_rl.envs.dmc import TaskSpec, make_env
from absmask_rl.envs.normalization import copy_normalization
from absmask_rl.evaluation import Evaluator
from absmask_rl.loggers import close_logger, make_logger
from absmask_rl.loops.off_policy import train_off_policy
from absmask_rl.loops.on_policy import train_on_policy
from absmask_rl.modules.mask import MaskRouting, make_mask_routing
from absmask_rl.monitor import TrainingMonitor
from absmask_rl.records import RunRecords, save_config
from absmask_rl.seeding import Seeds, derive_seeds, seed_everything

log = logging.getLogger(__name__)

AGENTS = {
    "sac": lambda cfg, masks, env: make_sac(cfg.algo, masks, env, cfg.device),
    "td3": lambda cfg, masks, env: make_td3(cfg.algo, masks, env, cfg.device),
    "ppo": lambda cfg, masks, env: make_ppo(cfg.algo, masks, env, cfg.device, cfg.total_frames),
}
LOOPS = {"off_policy": train_off_policy, "on_policy": train_on_policy}


def build_envs(
    cfg: DictConfig, seeds: Seeds, eval_distractor_generator: torch.Generator
) -> tuple[TransformedEnv, TransformedEnv | None]:
    """Training env (one DMC env) and, with ``eval.source=eval_env``, the evaluation env
    (``eval.episodes`` envs in lockstep, its distractor parameters drawn from
    ``eval_distractor_generator``, which the evaluator keeps drawing from when it re-samples)."""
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
        seeds.train_env,
        seeds.generator("train_distractors"),
        seeds.generator("train_noise"),
        ranges,
        **(ppo.env_options(cfg.algo) if on_policy else {}),
    )
    if cfg.eval.source != "eval_env":
        return train_env, None
    eval_env = make_env(
        task,
        *counts,
        seeds.eval_env,
        eval_distractor_generator,
        seeds.generator("eval_noise"),
        ranges,
        num_envs=cfg.eval.episodes,
        **(ppo.env_options(cfg.algo, evaluation=True) if on_policy else {}),
    )
    return train_env, eval_env


@dataclass
class Experiment:
    """Everything one run is made of, built from the config before any step is taken."""

    cfg: DictConfig
    run_dir: Path
    train_env: TransformedEnv
    eval_env: TransformedEnv | None
    masks: MaskRouting
    agent: SACAgent | TD3Agent | PPOAgent
    records: RunRecords
    logger: Logger | None
    monitor: TrainingMonitor


def build_experiment(cfg: DictConfig, run_dir: Path) -> Experiment:
    """Seed, save the resolved config, and build envs, mask, agent, logger and records."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run_dir)
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    seeds = derive_seeds(cfg.seed)
    seed_everything(seeds)
    eval_distractors = seeds.generator("eval_distractors")
    train_env, eval_env = build_envs(cfg, seeds, eval_distractors)
    labels = train_env.input_labels
    m = cfg.mask
    masks = make_mask_routing(
        m.mode, len(labels), m.get("temperature", 1.0), m.get("init", 0.0), m.get("lr"), cfg.device
    )
    agent = AGENTS[cfg.algo.name](cfg, masks, train_env)
    evaluator = None
    if eval_env is not None:
        # PPO's evaluation env normalises observations with the training statistics.
        sync = partial(copy_normalization, train_env, eval_env) if cfg.algo.family == "on_policy" else None
        e = cfg.eval
        evaluator = Evaluator(
            eval_env, eval_distractors, e.resample_distractors, e.max_steps, before_each=sync
        )
    records = RunRecords(run_dir, labels, list(masks.masks))
    name = f"{cfg.algo.name}-{cfg.task.name}-{cfg.mask.mode}-seed{cfg.seed}"
    logger = make_logger(cfg, run_dir, exp_name=name)
    monitor = TrainingMonitor(
        cfg, agent.policy, masks, labels, evaluator, records, logger, checkpoint=agent.state_dict
    )
    return Experiment(cfg, run_dir, train_env, eval_env, masks, agent, records, logger, monitor)


def run_experiment(exp: Experiment) -> dict:
    """Train, checkpoint and summarise; on any error, summarise as failed and re-raise."""
    try:
        LOOPS[exp.cfg.algo.family](exp.cfg, exp.train_env, exp.agent, exp.monitor)
        frames = exp.monitor.bar.n
        exp.records.save_checkpoint({**exp.agent.state_dict(), "frame": frames})
        return exp.records.write_summary(exp.cfg, frames, status="completed")
    except BaseException as e:
        frames = exp.monitor.bar.n
        exp.records.write_summary(exp.cfg, frames, status="failed", error=f"{type(e).__name__}: {e}")
        log.error("run failed at frame %d: %s (what was logged is kept in %s)", frames, e, exp.run_dir)
        raise
    finally:
        exp.monitor.bar.close()
        exp.records.close()
        close_logger(exp.logger)
        exp.train_env.close()
        if exp.eval_env is not None:
            exp.eval_env.close()


def train(cfg: DictConfig, run_dir: Path) -> dict:
    """Train one agent as configured; returns the ``summary.json`` content."""
    return run_experiment(build_experiment(cfg, run_dir))
