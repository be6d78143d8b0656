"""A trained job read back from its run directories, for the tools that run after training
(``evaluate.py``): its config, its latest checkpoint, and its agent rebuilt by ``train.py``'s own
builders with the checkpoint's weights, masks and (PPO) observation statistics loaded.

Nothing of training is rebuilt but what the policy needs: no replay buffer, records, loggers or
monitor (the agent object carries its optimizers, which are never stepped). A batch job comes back
as one agent of all its seeds, evaluated in one lockstep env as training evaluated it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import TransformedEnv

from absmask_rl.algos.agent import IncompatibleStateError
from absmask_rl.envs.distractors.family import DistractorFamily
from absmask_rl.envs.env import load_env_state
from absmask_rl.envs.tasks import TaskSpec
from absmask_rl.evaluation.evaluator import Evaluator
from absmask_rl.methods.base import Method
from absmask_rl.methods.registry import MethodError, method_entry
from absmask_rl.run import checkpoint, jobs
from absmask_rl.run.config import EvalConfig, load_saved_config
from absmask_rl.run.jobs import link_error
from absmask_rl.run.seeding import Seeds, derive_seeds, seed_everything
from absmask_rl.run.train import (
    batch_seeds,
    build_agent,
    build_envs,
    build_evaluator,
    build_method,
    seed_run_dirs,
)


class SavedRunError(ValueError):
    """A directory that holds no job ``evaluate.py`` can read; the message names it."""


@dataclass
class SavedJob:
    """A job directory's config (its first seed's ``config.yaml``) and latest checkpoint."""

    job_dir: Path
    run_dirs: list[Path]
    cfg: DictConfig
    job_state: dict
    seed_states: list[dict]

    @property
    def frame(self) -> int:
        return int(self.job_state["frame"])

    @property
    def seeds(self) -> list[int]:
        return batch_seeds(self.cfg)


def find_jobs(paths: Sequence[Path]) -> list[Path]:
    """Every job directory (one holding ``job_state.pt``) at or below ``paths``, sorted."""
    jobs: set[Path] = set()
    for root in map(Path, paths):
        if not root.is_dir():
            raise SavedRunError(f"{root} is not a directory")
        jobs |= {p.parent for p in root.rglob(checkpoint.JOB_STATE)}
    if not jobs:
        where = ", ".join(map(str, paths))
        raise SavedRunError(f"no checkpoint ({checkpoint.JOB_STATE}) at or below {where}")
    return sorted(jobs)


def load_job(job_dir: Path, frame: int | None = None) -> SavedJob:
    """The job in ``job_dir`` at its latest checkpoint; ``frame`` must be that checkpoint's frame
    (a run keeps its latest checkpoint only)."""
    job_dir = Path(job_dir)
    linked = link_error(job_dir)
    if linked is not None:
        raise SavedRunError(linked)
    first = job_dir / "config.yaml"
    if not first.exists():
        seed_dirs = sorted(job_dir.glob("seed*/config.yaml"))
        if not seed_dirs:
            raise SavedRunError(f"{job_dir} has a checkpoint but no config.yaml (not a run directory)")
        first = min(seed_dirs, key=lambda p: _seed_of(p.parent.name))  # by name: no file is parsed
    cfg = load_saved_config(first)
    try:  # the run's own code (plugins, classes named by import path) before anything is built
        jobs.load_plugins(cfg.plugins)
        method_entry(cfg)
        DistractorFamily.from_config(OmegaConf.to_container(cfg.distractors, resolve=True))
        TaskSpec.from_config(OmegaConf.to_container(cfg.task, resolve=True)).check()
    except (jobs.PluginError, MethodError, ValueError) as e:
        raise SavedRunError(str(e)) from None
    run_dirs = seed_run_dirs(cfg, job_dir)
    job_state, seed_states = checkpoint.load(job_dir, run_dirs, writable=False)  # the job is left as it is
    job = SavedJob(job_dir, run_dirs, cfg, job_state, seed_states)
    if frame is not None and frame != job.frame:
        raise SavedRunError(
            f"{job_dir}: frame {frame} is not kept; a run keeps its latest checkpoint only, "
            f"at frame {job.frame}"
        )
    return job


def _seed_of(name: str) -> float:
    """The seed a ``seed<s>`` folder's name gives (folders not so named sort last)."""
    digits = name.removeprefix("seed")
    return int(digits) if digits.isdigit() else float("inf")


@dataclass
class LoadedAgent:
    """A saved job's policy on a fresh evaluation env (``episodes`` sub-envs per seed)."""

    job: SavedJob
    cfg: DictConfig
    seeds: list[Seeds]
    policy: TensorDictModuleBase
    loss: nn.Module  # the agent's TorchRL loss: its critics, for the input-sensitivity probe
    method: Method
    labels: list[str]
    train_env: TransformedEnv
    eval_env: TransformedEnv
    evaluator: Evaluator

    @property
    def own_protocol(self) -> bool:
        """Whether this env can run the checkpoint's latest evaluation again: the run evaluated
        on an evaluation env of this many episodes and the checkpoint kept its start state."""
        saved = self.job.job_state.get("evaluator") or {}
        return (
            self.job.cfg.eval.source == "eval_env"
            and self.cfg.eval.episodes == self.job.cfg.eval.episodes
            and saved.get("start_state") is not None
        )

    def close(self) -> None:
        self.train_env.close()
        self.eval_env.close()


def load_agent(job: SavedJob, episodes: int | None = None, device: str | None = None) -> LoadedAgent:
    """Rebuild the job's envs and agent as training built them and load the checkpoint into them.
    ``episodes``: evaluation episodes per seed (default: the run's ``eval.episodes``)."""
    cfg = OmegaConf.create(OmegaConf.to_container(job.cfg, resolve=True))
    if cfg.eval.source != "eval_env":  # evaluated on training episodes (PPO's paper protocol)
        defaults = OmegaConf.to_container(OmegaConf.structured(EvalConfig))  # eval=default's values
        cfg.eval = {**defaults, "interval": cfg.eval.interval}
    if episodes is not None:
        cfg.eval.episodes = episodes
    if device is not None:
        cfg.device = device
    seeds = [derive_seeds(s) for s in batch_seeds(cfg)]
    seed_everything(seeds[0])
    eval_distractors = [s.generator("eval_distractors") for s in seeds]
    train_env, eval_env = build_envs(cfg, seeds, eval_distractors)
    labels = list(train_env.input_labels)
    method = build_method(cfg, len(labels), seeds)
    agent = build_agent(cfg, method, train_env, seeds)
    try:
        agent.load_seed_state_dicts(job.seed_states)
    except IncompatibleStateError as e:
        raise checkpoint.CheckpointError(f"{job.job_dir}: {e}") from e
    if cfg.algo.family == "on_policy":  # the observation statistics live in the training env
        train_env.reset()
        load_env_state(train_env, job.job_state["envs"]["train"])
    policy = agent.policy if cfg.algo.family == "on_policy" else agent.actor
    evaluator = build_evaluator(cfg, train_env, eval_env, eval_distractors)
    return LoadedAgent(job, cfg, seeds, policy, agent.loss, method, labels, train_env, eval_env, evaluator)
