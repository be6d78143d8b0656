"""Train one agent: ``python run.py algo=sac task=reacher-hard mask=critic seed=3``; ten seeds in
one process: ``python run.py task=reacher-hard batch_seeds=10``; continue a preempted job:
``python run.py <same overrides> resume=true hydra.run.dir=<job dir>``.

``python run.py --help`` lists the config groups and their choices; ``-m`` runs a Hydra sweep.

Exit codes: 0 completed (or nothing left to resume; a seed that diverged stops alone and the
others complete); 1 failed (every seed diverged included); 2 bad config, unreadable or
corrupt checkpoint or replay buffer, or a job directory that another trainer holds (one line on
stderr; ``HYDRA_FULL_ERROR=1`` shows the traceback); 3 a full disk or quota (one line naming the
file and the bytes needed; the last committed checkpoint is intact: free space, then
``resume=true``); 130 / 143 / 138 / 140 interrupted by SIGINT /
SIGTERM / SIGUSR1 / SIGUSR2, with a checkpoint to resume from (under submitit, its requeue
handler runs after the checkpoint). In a sweep (``-m``) a job that fails or has a bad config is recorded
as failed and the other jobs go on; the sweep then exits 1. A signal stops the whole sweep.
Under a launcher each job runs as many torch threads as it has CPUs (one under joblib, Ray's
``num_cpus``, Slurm's ``cpus_per_task``) unless ``num_threads`` says otherwise.
"""

import logging
import os
import shlex
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from absmask_rl.run.atomic import DISK_FULL_EXIT, DiskFullError
from absmask_rl.run.checkpoint import CheckpointError
from absmask_rl.run.config import ConfigError, validate
from absmask_rl.run.interrupts import Interrupted, ignore_while_exiting
from absmask_rl.run.job_lock import JobLockedError
from absmask_rl.run.overrides import missing_values, unknown_choices, unknown_keys
from absmask_rl.run.plugins import PluginError
from absmask_rl.run.plugins import load as load_plugins
from absmask_rl.run.task_presets import register
from absmask_rl.run.train import train


def launcher_threads(launcher: DictConfig) -> int | None:
    """Torch threads for a job that shares its machine with others: one under joblib, the job's
    ``num_cpus`` under Ray and its ``cpus_per_task`` under Slurm (torch's default is one thread per
    core of the machine, which packed jobs would oversubscribe where Slurm binds no CPUs);
    ``None`` (torch's default) for a single local process."""
    target = str(launcher.get("_target_", "")).lower()
    if "joblib" in target:
        return 1
    if "ray" in target:
        return max(1, int(OmegaConf.select(launcher, "ray.remote.num_cpus", default=1) or 1))
    if "submitit" in target and launcher.get("cpus_per_task"):
        return int(launcher.cpus_per_task)
    return None


def resume_command(overrides: list[str], job_dir: Path) -> str:
    """The command that continues the job in ``job_dir``: its own overrides (a sweep job's
    included), its directory and ``resume=true``, quoted for a POSIX shell."""
    own = {"resume", "hydra.run.dir"}
    kept = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in own]
    return shlex.join(["python", "run.py", *kept, f"hydra.run.dir={job_dir}", "resume=true"])


CONF = Path(__file__).parent / "conf"
register(CONF)  # task=<any dm_control suite task or Gymnasium MuJoCo v5 id>


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    """Returns the mean final evaluation return of the job's seeds (what Hydra sweepers optimise)."""
    # A log handler that cannot write (a full disk) stays quiet instead of printing a traceback
    # per record: the run's own error line says what happened (the logging docs' production setting).
    logging.raiseExceptions = False
    hydra_cfg = HydraConfig.get()
    if cfg.num_threads is None:
        cfg.num_threads = launcher_threads(hydra_cfg.launcher)
    try:
        load_plugins(cfg.get("plugins"))  # what they register is validated like the built-ins
        validate(cfg)
        summaries = train(cfg, Path(hydra_cfg.runtime.output_dir))
    except (ConfigError, CheckpointError, JobLockedError, PluginError) as e:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # in a sweep: this job fails, the others go on
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except DiskFullError as e:  # the last checkpoint is intact: free space, then resume
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        print(f"error: {e}", file=sys.stderr)
        sys.exit(DISK_FULL_EXIT)
    except FloatingPointError as e:  # every seed diverged; their summaries say where
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
    except Interrupted as e:
        ignore_while_exiting()
        job_dir = Path(hydra_cfg.runtime.output_dir)
        print(f"resume with: {resume_command(list(hydra_cfg.overrides.task), job_dir)}", file=sys.stderr)
        e.hand_over()  # submitit's requeue, now that the checkpoint is on disk
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
    finals = [s["final_return"] for s in summaries if s["final_return"] is not None]
    return sum(finals) / len(finals) if finals else None


if __name__ == "__main__":
    unknown = unknown_choices(sys.argv[1:], CONF) + missing_values(sys.argv[1:])
    if not unknown:  # the choices exist: compose with them and check every key=value's key
        unknown = unknown_keys(sys.argv[1:], CONF)
    if unknown:
        print("\n".join(f"error: {line}" for line in unknown), file=sys.stderr)
        sys.exit(2)
    main()
