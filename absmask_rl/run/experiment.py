"""The :class:`Experiment`: everything one job is made of, built by
:func:`absmask_rl.run.train.build_experiment` and read by the checkpoint
(:mod:`absmask_rl.run.checkpoint`). A module of its own so that what builds an experiment and
what saves or restores one both import it, not each other."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.record.loggers import Logger

from absmask_rl.algos.ppo import PPOAgent
from absmask_rl.algos.sac import SACAgent
from absmask_rl.algos.td3 import TD3Agent
from absmask_rl.methods.base import Method
from absmask_rl.run.monitor import TrainingMonitor
from absmask_rl.run.records import RunRecords
from absmask_rl.run.seeding import Seeds


@dataclass
class Experiment:
    """Everything one job is made of, built from the config before any step is taken."""

    cfg: DictConfig
    job_dir: Path
    job_id: str  # drawn when the job starts; every checkpoint file of the job carries it
    run_dirs: list[Path]
    seed_cfgs: list[DictConfig]
    seeds: list[Seeds]
    train_env: TransformedEnv
    eval_env: TransformedEnv | None
    method: Method
    agent: SACAgent | TD3Agent | PPOAgent
    replay: TensorDictReplayBuffer | None
    records: list[RunRecords]
    loggers: list[Logger | None]
    monitor: TrainingMonitor
