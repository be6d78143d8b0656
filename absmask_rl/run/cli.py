"""The command line's answers before training: a bad group choice, key, type, value or
combination is one line and exit 2, before Hydra makes any directory and before torch is imported.

Choices are checked before anything is composed (:func:`unknown_choices`: ``distractors=foo``
names the allowed presets and the closest, instead of Hydra's multi-line
``MissingConfigException``); then each job's config is composed once and validated once
(:func:`config_errors`, through :func:`absmask_rl.run.config.compose`). The overrides are parsed
with Hydra's own ``OverridesParser``, so sweeps (``distractors=paper,ou``), ``+experiment=...`` and
quoting behave exactly as Hydra reads them.
"""

from __future__ import annotations

import difflib
import importlib.resources
import itertools
import logging
import os
import shutil
import signal
import sys
from collections import Counter
from collections.abc import Sequence
from contextlib import suppress
from pathlib import Path
from typing import NoReturn

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType
from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from absmask_rl.run.jobs import (
    DISK_FULL_EXIT,
    DiskFullError,
    Interrupted,
    JobLockedError,
    PluginError,
    exists_error,
    expand_resume,
    holds_job,
    ignore_while_exiting,
    is_multirun,
    job_dir_of,
    link_error,
    load_plugins,
    pasteable,
    resume_command,
    resume_error,
    saved_overrides,
    seed_statuses,
    unwritable_error,
)

LISTED = 20  # a group with more presets is summarised, not listed, in an error


SEARCHPATH = "hydra.searchpath"


def search_dirs(argv: Sequence[str]) -> list[Path]:
    """The config directories a ``hydra.searchpath=[file://dir, pkg://module]`` override of the
    command line adds (Hydra's own way to bring presets of your own; ``pkg://`` read through
    ``importlib.resources``)."""
    raw = [a.lstrip("+") for a in argv if a.lstrip("+").startswith(f"{SEARCHPATH}=")]
    try:
        entries = OverridesParser.create().parse_overrides(raw[-1:])[0].value() if raw else []
    except Exception:  # Hydra reports a malformed override itself
        return []
    dirs = []
    for entry in entries if isinstance(entries, list) else [entries]:
        entry = str(entry)
        if entry.startswith("file://"):
            dirs.append(Path(entry.removeprefix("file://")))
        elif entry.startswith("pkg://"):
            package = entry.removeprefix("pkg://").replace("/", ".")
            with suppress(ImportError, TypeError):  # Hydra says so itself
                dirs.append(Path(str(importlib.resources.files(package))))
    return dirs


def available(conf_dir: Path, group: str, extra_dirs: Sequence[Path] = ()) -> list[str]:
    """The presets of config group ``group`` (``conf/<group>/*.yaml``, those of the search path's
    ``extra_dirs`` and those registered with Hydra's ConfigStore, e.g. every task name), sorted."""
    names = {p.stem for d in (Path(conf_dir), *extra_dirs) for p in (Path(d) / group).glob("*.yaml")}
    with suppress(OSError):  # ConfigStore.list: no such group
        names |= {n.removesuffix(".yaml") for n in ConfigStore.instance().list(group)}
    return sorted(names)


def unknown_choices(argv: Sequence[str], conf_dir: Path) -> list[str]:
    """One message per command-line choice of a config group of ``conf_dir`` that has no preset
    (the project's own groups; ``hydra/...`` is left to Hydra)."""
    overrides = [a for a in argv if "=" in a and not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:  # Hydra reports a malformed override itself, with its grammar's message
        return []
    extra, errors = search_dirs(argv), []
    for o in parsed:
        group = o.key_or_group
        if o.type == OverrideType.DEL or group.startswith("hydra") or not (Path(conf_dir) / group).is_dir():
            continue  # hydra/*: Hydra and its plugins add choices of their own (basic, joblib, ...)
        choices = available(conf_dir, group, extra)
        for value in list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.value()]:
            if isinstance(value, str) and "${" not in value and value not in choices:
                close = difflib.get_close_matches(value, choices, n=3)
                hint = f" (did you mean {' or '.join(close)}?)" if close else ""
                listed = f"{len(choices)} presets, listed by absmask-run --help"
                allowed = ", ".join(choices) if len(choices) <= LISTED else listed
                errors.append(f"{group}={value} is not a preset{hint}; allowed: {allowed}")
    return errors


MAX_JOBS = 16  # jobs of a sweep checked before it starts


def _distractor_keys(cfg: DictConfig, overrides: Sequence[str]) -> None:
    """A ``distractors.<key>=`` of the command line that neither the schema nor the chosen kinds
    declare (the group is open to the kinds' options, so Hydra would add it unread)."""
    from absmask_rl.envs.distractors.family import kind_spec
    from absmask_rl.run.config import ConfigError, DistractorsConfig

    d = cfg.distractors
    known = set(DistractorsConfig.__dataclass_fields__)
    for block in ("controllable", "uncontrollable"):
        known |= set(kind_spec(block, str(d[block])).options)
    for o in overrides:
        key = o.split("=", 1)[0]
        if key.startswith("distractors.") and key.removeprefix("distractors.") not in known:
            close = difflib.get_close_matches(key, [f"distractors.{k}" for k in sorted(known)], n=3)
            hint = f" (did you mean {' or '.join(close)}?)" if close else ""
            raise ConfigError(
                f"{key} is not a config key of distractors.controllable={d.controllable} or "
                f"uncontrollable={d.uncontrollable}{hint}; absmask-run --cfg job lists every key"
            )


def job_error(job: Sequence[str], conf_dir: Path) -> str | None:
    """The first error of one job's config: composed once (Hydra's compose API, before Hydra makes
    any directory), its plugins imported, validated once; ``None`` if it passes or Hydra cannot
    compose it (Hydra then says why itself)."""
    from absmask_rl.run.config import ConfigError, compose, validate  # after the choices: a bad one is faster

    overrides = [a for a in job if "=" in a and not a.startswith("-")]
    kept = [a for a in overrides if not a.lstrip("+~").startswith("hydra.") or SEARCHPATH in a]
    try:
        cfg = compose(conf_dir, kept)
        load_plugins(cfg.plugins)  # what they register is validated like the built-ins
        _distractor_keys(cfg, kept)
        validate(cfg)
    except (ConfigError, PluginError) as e:
        return str(e)
    except Exception:  # a composition error: Hydra reports it itself, in its own words
        return None
    return None


def method_choice(argv: Sequence[str], conf_dir: Path) -> list[str]:
    """``mask.mode=X`` without a ``mask=`` choice chooses the method: ``mask=X`` where ``X`` is a
    preset, else ``mask=none mask.mode=X`` (a plugin's method, whose ``Config`` then decides
    every key), never the default preset's keys under another method's name. A sweep of
    presets (``mask.mode=critic,actor``) becomes ``mask=critic,actor``; anything else is left
    as it is."""
    if any(a.lstrip("+~").startswith("mask=") for a in argv):
        return list(argv)
    presets = available(conf_dir, "mask", search_dirs(argv))
    rewritten = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and key == "mask.mode" and "${" not in value:
            modes = value.split(",")
            if all(m in presets for m in modes):
                arg = f"mask={value}"
            elif len(modes) == 1:
                rewritten.append("mask=none")
        rewritten.append(arg)
    return rewritten


def help_text(argv: Sequence[str], conf_dir: Path) -> str | None:
    """``run.py --help``: the header and footer of ``conf/hydra/help/absmask.yaml`` around every
    config group's presets (those of a ``hydra.searchpath`` override too), as Hydra's help template
    prints them; ``None`` when the command line asks for no help, or overrides ``hydra.help``
    (left to Hydra). Listed from the config tree (:func:`available`), not by Hydra's
    ``format_config_groups``, which composes a repository per group and deep-copies the
    ConfigStore for each: over a second of CPU for these groups."""
    if not {"--help", "-h"} & set(argv) or any(a.lstrip("+~").startswith("hydra.help") for a in argv):
        return None
    from omegaconf import OmegaConf

    text = OmegaConf.load(Path(conf_dir) / "hydra" / "help" / "absmask.yaml")
    extra = search_dirs(argv)
    dirs = {  # every group, nested ones too (experiment/ratio), as Hydra lists them
        p.relative_to(d).as_posix()
        for d in (Path(conf_dir), *extra)
        if d.is_dir()
        for p in d.rglob("*")
        if p.is_dir() and p.relative_to(d).parts[0] != "hydra"
    }
    listing = "\n".join(f"{g}: {', '.join(available(conf_dir, g, extra))}" for g in sorted(dirs))
    return f"{text.header}\n== Config groups (group=option) ==\n\n{listing}\n\n\n{text.footer}\n"


INFO_FLAGS = ("--help", "-h", "--hydra-help", "--cfg", "-c", "--info", "-i", "--shell-completion", "-sc")


def asks_info(argv: Sequence[str]) -> bool:
    """Whether the command line asks Hydra for information (help, the config) instead of a run."""
    return any(a.split("=")[0] in INFO_FLAGS for a in argv)


def config_errors(argv: Sequence[str], conf_dir: Path) -> list[str]:
    """The one-line errors of the command line's config, checked before Hydra makes a directory,
    so a rejected config leaves nothing behind. A single run: its config's first error. A sweep
    (``-m``): an empty sweep; a key no job has; or the errors when every job checked (up to
    :data:`MAX_JOBS`) is refused: a sweep where only some jobs are refused runs, those jobs
    failing alone. Nothing for ``--help``, ``--cfg``..."""
    if asks_info(argv):
        return []
    if not is_multirun(argv):
        return [e for e in [job_error(argv, conf_dir)] if e]
    jobs, empty = sweep_jobs(argv)
    if empty:
        return [f"the sweep has no job: {' '.join(empty)} expands to no value"]
    groups = [a.split("=", 1)[0] for a in argv if "," in a]
    swept = {g for g in groups if (Path(conf_dir) / g.lstrip("+")).is_dir()}  # group choices swept
    errors = {}
    for job in jobs:
        error = job_error(job, conf_dir)
        if error and "is not a config key" in error and swept:
            choices = " ".join(o for o in job if o.split("=", 1)[0] in swept)
            error = error.replace(" is not a config key", f" is not a config key with {choices}", 1)
        errors[error] = errors.get(error, 0) + 1
    unknown = sorted(e for e in errors if e and "is not a config key" in e)
    if unknown or (jobs and None not in errors):
        return unknown or sorted(errors)
    return []


def sweep_jobs(argv: Sequence[str]) -> tuple[list[list[str]], list[str]]:
    """The jobs of a ``-m`` command line as Hydra's basic sweeper expands them (every combination
    of the sweep overrides, the others in each, up to :data:`MAX_JOBS`), and the sweep
    overrides that expand to no value at all (``seed=range(0)``: a sweep of no job). A sweep that
    cannot be listed (``interval(...)``: a range an optimising sweeper samples, Optuna's) gives no
    jobs: they are known only once the sweeper runs, and each is checked then."""
    overrides = [a for a in argv if "=" in a and not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:
        return [], []
    axes, empty = [], []
    for raw, o in zip(overrides, parsed, strict=True):
        key = raw.split("=", 1)[0]
        if o.is_sweep_override() and not (o.is_choice_sweep() or o.is_range_sweep()):
            return [], []
        values = list(o.sweep_string_iterator()) if o.is_sweep_override() else [raw.split("=", 1)[1]]
        if not values:
            empty.append(raw)
        axes.append([f"{key}={v}" for v in values])
    return [list(c) for c in itertools.islice(itertools.product(*axes), MAX_JOBS)], empty


# The command itself: ``absmask-run`` (installed by pip) and ``python run.py`` (the checkout's
# wrapper) both call main().

STARTED: list[Path] = []  # the job directory, once Hydra has made it
STARTUP_FILES = {".hydra", "run.log", "trainer.lock"}  # what a run leaves before its config.yaml
CHECKED: list[bool] = []  # the command line's config was composed and validated before Hydra ran


def _interrupted_during_startup(signum: int, frame: object) -> None:
    """SIGINT or SIGTERM before the run's own handlers (:mod:`absmask_rl.run.jobs`) are
    installed: one line and exit 128 + signal, never an import's traceback, saying what is on
    disk: a job whose last checkpoint is intact (a resume's restore), a job with no checkpoint yet
    (``resume=<dir>`` starts it from frame 0), or nothing of the job (before Hydra made the
    directory, or one holding only what start-up made, removed here)."""
    name = signal.Signals(signum).name
    job = STARTED[0] if STARTED else _hydra_job_dir()
    where = "nothing was written"
    command = resume_command(saved_overrides(job), job) if job is not None else ""
    if job is not None and (job / "job_state.pt").exists():
        where = f"{job}'s last checkpoint is intact ({command} continues from it)"
    elif job is not None and holds_job(job):
        where = f"{job} has no checkpoint yet ({command} starts it from frame 0)"
    elif job is not None and job.is_dir():
        if {p.name for p in job.iterdir()} <= STARTUP_FILES:
            shutil.rmtree(job, ignore_errors=True)  # what Hydra and the lock made for this run only
            where = f"nothing of the job was written ({job}, made for it, removed)"
    print(f"interrupted by {name} during start-up: {where}", file=sys.stderr, flush=True)
    os._exit(128 + signum)


def _hydra_job_dir() -> Path | None:
    """The directory Hydra chose for this run, once it has (before :func:`train_job` is called)."""
    try:
        return Path(HydraConfig.get().runtime.output_dir) if HydraConfig.initialized() else None
    except Exception:  # not yet set: Hydra has made no directory
        return None


def launcher_threads(launcher: DictConfig) -> int | None:
    """Torch threads for a job that shares its machine with others: one under joblib, the job's
    ``num_cpus`` under Ray and its ``cpus_per_task`` under Slurm (torch's default is one thread per
    core of the machine, which packed jobs would oversubscribe where Slurm binds no CPUs);
    ``None`` (torch's default) for a single local process."""
    from omegaconf import OmegaConf

    target = str(launcher.get("_target_", "")).lower()
    if "joblib" in target:
        return 1
    if "ray" in target:
        return max(1, int(OmegaConf.select(launcher, "ray.remote.num_cpus", default=1) or 1))
    if "submitit" in target and launcher.get("cpus_per_task"):
        return int(launcher.cpus_per_task)
    return None


def _fail(e: BaseException, line: str, code: int, multirun: bool) -> NoReturn:
    """A job's error: raised on in a sweep (this job fails, the others go on) or with
    ``HYDRA_FULL_ERROR=1``; otherwise one line and ``code``."""
    if os.environ.get("HYDRA_FULL_ERROR") == "1" or multirun:
        raise e
    print(f"error: {line}", file=sys.stderr)
    sys.exit(code)


def train_job(cfg: DictConfig) -> float | None:
    """One job: train it and return the mean final evaluation return of its seeds (what Hydra
    sweepers optimise)."""
    # A log handler that cannot write (a full disk) stays quiet instead of printing a traceback
    # per record: the run's own error line says what happened (the logging docs' production setting).
    logging.raiseExceptions = False
    from absmask_rl.methods.base import UnheardHookError
    from absmask_rl.run.checkpoint import CheckpointError
    from absmask_rl.run.config import ConfigError, validate
    from absmask_rl.run.train import flush_subnormals, train

    flush_subnormals()
    hydra_cfg = HydraConfig.get()
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    job_dir = Path(hydra_cfg.runtime.output_dir)
    STARTED[:] = [job_dir]
    if cfg.num_threads is None:
        cfg.num_threads = launcher_threads(hydra_cfg.launcher)
    try:
        if not (CHECKED and not multirun):  # a sweep's job: checked as it starts
            load_plugins(cfg.plugins)  # what they register is validated like the built-ins
            validate(cfg)
        summaries = train(cfg, job_dir)
    except (ConfigError, CheckpointError, JobLockedError, PluginError, UnheardHookError) as e:
        _fail(e, str(e), 2, multirun)
    except DiskFullError as e:  # the last checkpoint is intact: free space, then resume
        _fail(e, str(e), DISK_FULL_EXIT, multirun)
    except PermissionError as e:  # a job file that cannot be written (another owner, chattr +i)
        path = e.filename2 or e.filename
        line = f"{path} cannot be written ({e.strerror})" if path else str(e)
        _fail(e, f"{line}: make it writable, then rerun", 2, multirun)
    except FloatingPointError as e:  # every seed diverged; their summaries say where
        _fail(e, str(e), 1, multirun)
    except Interrupted as e:
        ignore_while_exiting()
        print(f"resume with: {resume_command(list(hydra_cfg.overrides.task), job_dir)}", file=sys.stderr)
        if e.previous_handler is not _interrupted_during_startup:  # that one would say "no checkpoint"
            e.hand_over()  # submitit's requeue, now that the checkpoint is on disk
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
    finals = [s["final_return"] for s in summaries if s["final_return"] is not None]
    if not multirun:  # where the results are, and the one command that plots them
        mean = f", mean final return {sum(finals) / len(finals):.1f}" if finals else ""
        print(f"done: {len(summaries)} run(s) in {job_dir}{mean} (evaluations.csv, summary.json)")
        print(f"plot them: {pasteable('absmask-report', str(job_dir))}")
    return sum(finals) / len(finals) if finals else None


SWEEPS: list[Path] = []  # the sweep's directory, once Hydra's sweeper starts (-m)
FAILED_JOBS: list[Path] = []  # the sweep's jobs that failed in this process


class SweepSummary(Callback):
    """Notes the sweep's directory where a ``-m`` sweep starts, in the process that launches it
    (for every launcher), so that :func:`main` can close the sweep as a run closes: Hydra's basic
    sweeper raises a failed job's error before its ``on_multirun_end`` hook runs."""

    def on_multirun_start(self, config: DictConfig, **kwargs: object) -> None:
        SWEEPS[:] = [Path(config.hydra.sweep.dir)]

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: object) -> None:
        """A job that failed in this process (the local launcher's, where the sweep's closing
        lines are printed) counts as failed there, whatever its directory held before (a
        refused resume touches nothing, so its old summary says ``completed``)."""
        if job_return.status == JobStatus.FAILED:
            FAILED_JOBS.append(Path(config.hydra.runtime.output_dir))


def job_outcome(job_dir: Path) -> str:
    """A job's outcome from its seeds' statuses (:func:`~absmask_rl.run.jobs.seed_statuses`):
    ``failed`` (no seed started, a seed without a readable summary, or a failed one),
    ``interrupted``, ``diverged`` (a seed diverged) or ``completed``."""
    statuses = seed_statuses(job_dir)
    if not statuses or None in statuses:
        return "failed"
    for outcome in ("failed", "interrupted", "diverged"):
        if outcome in statuses:
            return outcome
    return "completed" if set(statuses) == {"completed"} else "failed"


def sweep_lines(sweep_dir: Path, failed: Sequence[Path] = ()) -> list[str]:
    """The sweep's closing lines: its jobs (the directories Hydra made, ``.hydra`` in each; no
    link followed) by outcome (``failed``: jobs known to have failed in this launch), and the
    command that plots them."""
    jobs = []
    for root, dirs, _ in os.walk(sweep_dir):
        if ".hydra" in dirs and Path(root) != Path(sweep_dir):
            jobs.append(Path(root))
        dirs[:] = [d for d in dirs if d not in (".hydra", "replay", "wandb", "report", "evaluate")]
    failed = {Path(d).resolve() for d in failed}
    counts = Counter("failed" if d.resolve() in failed else job_outcome(d) for d in jobs)
    shown = ["completed", "failed", "diverged", *(["interrupted"] if counts["interrupted"] else [])]
    outcomes = ", ".join(f"{counts[o]} {o}" for o in shown)
    return [
        f"done: {len(jobs)} jobs in {sweep_dir} ({outcomes})",
        f"plot them: {pasteable('absmask-report', str(sweep_dir))}",
    ]


def pre_checks(argv: list[str], conf_dir: Path) -> list[str]:
    """The one-line errors of the command line, before Hydra makes any directory: a bad group
    choice, ``resume=true`` pointing at no job (never a silent fresh start), a read-only
    directory, a fresh run into a job, a link in the job directory, then the config composed
    once and validated once."""
    from absmask_rl.run.config import register_schemas

    unknown = unknown_choices(argv, conf_dir)
    if not unknown:
        run_dir = job_dir_of(argv)
        errors = [
            resume_error(argv),
            exists_error(argv),
            run_dir and link_error(run_dir),
            unwritable_error(argv),
        ]
        unknown = [e for e in errors if e][:1]
    if not unknown:
        register_schemas()  # the schemas the presets start from, before Hydra composes
        unknown = config_errors(argv, conf_dir)
        CHECKED.append(not unknown)
    return unknown


def main() -> None:
    """``absmask-run`` / ``python run.py``: train one job, or a sweep with ``-m``.

    Exit codes: 0 completed (or nothing left to resume; a seed that diverged stops alone and the
    others complete); 1 failed (every seed diverged included); 2 bad config, unreadable, corrupt or
    foreign checkpoint or replay buffer, a job directory that another trainer holds, that holds a
    job (a fresh run without ``overwrite=true``) or a link, or a file of it that cannot be written
    (one line on stderr; ``HYDRA_FULL_ERROR=1`` shows the traceback); 3 a full disk or quota (one
    line naming the file and the bytes needed; the last committed checkpoint is intact: free
    space, then ``resume=true``); 130 / 143 / 138 / 140 interrupted by SIGINT / SIGTERM / SIGUSR1 /
    SIGUSR2, with a checkpoint to resume from (under submitit, its requeue handler runs after the
    checkpoint). In a sweep (``-m``) a job that fails or has a bad config is recorded as failed and
    the other jobs go on; the sweep then exits 1. A signal stops the whole sweep. Under a launcher
    each job runs as many torch threads as it has CPUs (one under joblib, Ray's ``num_cpus``,
    Slurm's ``cpus_per_task``) unless ``num_threads`` says otherwise.
    """
    for signum in (signal.SIGINT, signal.SIGTERM):  # a launcher's worker never runs main()
        signal.signal(signum, _interrupted_during_startup)
    from absmask_rl.envs import configure

    configure()  # before dm_control is imported: a headless renderer, MuJoCo's known warnings quiet
    from absmask_rl.envs.tasks import CONF, register
    from absmask_rl.run.config import integral_numbers

    register(CONF)  # task=<any dm_control suite task or Gymnasium MuJoCo v5 id>
    if (text := help_text(sys.argv[1:], CONF)) is not None:  # Hydra's own takes over a second of CPU
        print(text)
        sys.exit(0)
    sys.argv[1:] = expand_resume(sys.argv[1:])  # resume=<job dir>: its directory, resume=true
    sys.argv[1:] = integral_numbers(sys.argv[1:])  # total_frames=1e4: 10000
    sys.argv[1:] = method_choice(sys.argv[1:], CONF)  # mask.mode=my_method: its Config's keys only
    errors = pre_checks(sys.argv[1:], CONF)
    if errors:
        print("\n".join(f"error: {line}" for line in errors), file=sys.stderr)
        sys.exit(2)
    if not asks_info(sys.argv[1:]):
        # Before Hydra opens the job's run.log, so that MuJoCo's and absl's import-time log lines
        # go to the console only: a trainer that the job's lock refuses writes nothing there.
        import absmask_rl.run.train  # noqa: F401
    try:
        hydra.main(config_path=str(CONF), config_name="config", version_base=None)(train_job)()
    finally:  # a sweep ends as a run does, however its jobs ended
        if SWEEPS:
            print("\n".join(sweep_lines(SWEEPS[0], FAILED_JOBS)), flush=True)
