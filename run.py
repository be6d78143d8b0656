"""Train one agent: ``python run.py algo=sac task=reacher-hard mask=critic seed=3``; ten seeds in
one process: ``python run.py task=reacher-hard batch_seeds=10``; continue a preempted job:
``python run.py <same overrides> resume=<job dir>`` (short for ``hydra.run.dir=<job dir>
resume=true``; a ``resume`` that points at no job is refused, naming the latest interrupted one).

``python run.py --help`` lists the config groups and their choices; ``-m`` runs a Hydra sweep.

Exit codes: 0 completed (or nothing left to resume; a seed that diverged stops alone and the
others complete); 1 failed (every seed diverged included); 2 bad config, unreadable, corrupt or
foreign checkpoint or replay buffer, a job directory that another trainer holds, that holds a job
(a fresh run without ``overwrite=true``) or a link, or a file of it that cannot be written (one
line on stderr; ``HYDRA_FULL_ERROR=1`` shows the traceback); 3 a full disk or quota (one line
naming the file and the bytes needed; the last committed checkpoint is intact: free space, then
``resume=true``); 130 / 143 / 138 / 140 interrupted by SIGINT / SIGTERM / SIGUSR1 / SIGUSR2, with
a checkpoint to resume from (under submitit, its requeue handler runs after the checkpoint).
In a sweep (``-m``) a job that fails or has a bad config is recorded
as failed and the other jobs go on; the sweep then exits 1. A signal stops the whole sweep.
Under a launcher each job runs as many torch threads as it has CPUs (one under joblib, Ray's
``num_cpus``, Slurm's ``cpus_per_task``) unless ``num_threads`` says otherwise.
"""

import logging
import os
import shlex
import shutil
import signal
import sys
from pathlib import Path

STARTED: list[Path] = []  # the job directory, once Hydra has made it
STARTUP_FILES = {".hydra", "run.log", "trainer.lock"}  # what a run leaves before its config.yaml


def _interrupted_during_startup(signum: int, frame: object) -> None:
    """SIGINT or SIGTERM before the run's own handlers (:mod:`absmask_rl.run.jobs`) are
    installed: one line and exit 128 + signal, never an import's traceback, saying what is on
    disk: a job whose last checkpoint is intact (a resume's restore), a job with no checkpoint yet
    (``resume=<dir>`` starts it from frame 0), or nothing of the job (before Hydra made the
    directory, or one holding only what start-up made, removed here)."""
    from absmask_rl.run.jobs import holds_job  # stdlib only, and maybe not imported yet

    name = signal.Signals(signum).name
    job = STARTED[0] if STARTED else _hydra_job_dir()
    where = "nothing was written"
    if job is not None and (job / "job_state.pt").exists():
        where = f"{job}'s last checkpoint is intact (python run.py resume={job} continues from it)"
    elif job is not None and holds_job(job):
        where = f"{job} has no checkpoint yet (python run.py resume={job} starts it from frame 0)"
    elif job is not None and job.is_dir():
        if {p.name for p in job.iterdir()} <= STARTUP_FILES:
            shutil.rmtree(job, ignore_errors=True)  # what Hydra and the lock made for this run only
            where = f"nothing of the job was written ({job}, made for it, removed)"
    print(f"interrupted by {name} during start-up: {where}", file=sys.stderr, flush=True)
    os._exit(128 + signum)


def _hydra_job_dir() -> Path | None:
    """The directory Hydra chose for this run, once it has (before :func:`main` is called)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir) if HydraConfig.initialized() else None
    except Exception:  # not yet set: Hydra has made no directory
        return None


if __name__ == "__main__":  # not in a launcher's worker, whose scheduler has handlers of its own
    for _signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_signum, _interrupted_during_startup)

from absmask_rl.envs import configure

configure()  # before dm_control is imported: a headless renderer, MuJoCo's known warnings quiet

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from absmask_rl.envs.tasks import register

# Light imports only up to main(): --help, a bad choice or key and a refused resume answer before
# torch and TorchRL are imported (seconds, not the ten or more the training stack takes).
from absmask_rl.run.cli import config_errors, help_text, unknown_choices
from absmask_rl.run.jobs import (
    DISK_FULL_EXIT,
    DiskFullError,
    Interrupted,
    JobLockedError,
    PluginError,
    exists_error,
    expand_resume,
    ignore_while_exiting,
    job_dir_of,
    link_error,
    load_plugins,
    resume_error,
    unwritable_error,
)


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


CHECKED: list[bool] = []  # the command line's config was composed and validated before Hydra ran


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    """Returns the mean final evaluation return of the job's seeds (what Hydra sweepers optimise)."""
    # A log handler that cannot write (a full disk) stays quiet instead of printing a traceback
    # per record: the run's own error line says what happened (the logging docs' production setting).
    logging.raiseExceptions = False
    from absmask_rl.methods.base import UnheardHookError
    from absmask_rl.run.checkpoint import CheckpointError
    from absmask_rl.run.config import ConfigError, validate
    from absmask_rl.run.train import flush_subnormals, train

    flush_subnormals()

    hydra_cfg = HydraConfig.get()
    STARTED[:] = [Path(hydra_cfg.runtime.output_dir)]
    if cfg.num_threads is None:
        cfg.num_threads = launcher_threads(hydra_cfg.launcher)
    try:
        if not (CHECKED and hydra_cfg.mode == RunMode.RUN):  # a sweep's job: checked as it starts
            load_plugins(cfg.plugins)  # what they register is validated like the built-ins
            validate(cfg)
        summaries = train(cfg, Path(hydra_cfg.runtime.output_dir))
    except (ConfigError, CheckpointError, JobLockedError, PluginError, UnheardHookError) as e:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # in a sweep: this job fails, the others go on
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except DiskFullError as e:  # the last checkpoint is intact: free space, then resume
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        print(f"error: {e}", file=sys.stderr)
        sys.exit(DISK_FULL_EXIT)
    except PermissionError as e:  # a job file that cannot be written (another owner, chattr +i)
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        path = e.filename2 or e.filename
        line = f"{path} cannot be written ({e.strerror})" if path else str(e)
        print(f"error: {line}: make it writable, then rerun", file=sys.stderr)
        sys.exit(2)
    except FloatingPointError as e:  # every seed diverged; their summaries say where
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
    except Interrupted as e:
        ignore_while_exiting()
        job_dir = Path(hydra_cfg.runtime.output_dir)
        print(f"resume with: {resume_command(list(hydra_cfg.overrides.task), job_dir)}", file=sys.stderr)
        if e.previous_handler is not _interrupted_during_startup:  # that one would say "no checkpoint"
            e.hand_over()  # submitit's requeue, now that the checkpoint is on disk
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
    finals = [s["final_return"] for s in summaries if s["final_return"] is not None]
    if hydra_cfg.mode == RunMode.RUN:  # where the results are, and the one command that plots them
        job_dir = Path(hydra_cfg.runtime.output_dir)
        mean = f", mean final return {sum(finals) / len(finals):.1f}" if finals else ""
        print(f"done: {len(summaries)} run(s) in {job_dir}{mean} (evaluations.csv, summary.json)")
        print(f"plot them: python report.py {shlex.quote(str(job_dir))}")
    return sum(finals) / len(finals) if finals else None


if __name__ == "__main__":
    if (text := help_text(sys.argv[1:], CONF)) is not None:  # Hydra's own takes over a second of CPU
        print(text)
        sys.exit(0)
    from absmask_rl.run.config import integral_numbers, register_schemas

    sys.argv[1:] = expand_resume(sys.argv[1:])  # resume=<job dir>: its directory, resume=true
    sys.argv[1:] = integral_numbers(sys.argv[1:])  # total_frames=1e4: 10000
    unknown = unknown_choices(sys.argv[1:], CONF)
    if not unknown:  # resume=true pointing at no job (never a silent fresh start), a read-only dir,
        # a fresh run into a job, a link in the job directory
        argv, run_dir = sys.argv[1:], job_dir_of(sys.argv[1:])
        errors = [
            resume_error(argv),
            exists_error(argv),
            run_dir and link_error(run_dir),
            unwritable_error(argv),
        ]
        unknown = [e for e in errors if e][:1]
    if not unknown:  # composed once and validated once, before Hydra makes its directory
        register_schemas()  # the schemas the presets start from, before Hydra composes
        unknown = config_errors(sys.argv[1:], CONF)
        CHECKED.append(not unknown)
    if unknown:
        print("\n".join(f"error: {line}" for line in unknown), file=sys.stderr)
        sys.exit(2)
    main()
