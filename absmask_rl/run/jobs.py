"""A job directory and the process that trains it, before and around the training stack.

Only the standard library here: ``run.py`` answers from this module (a ``resume`` that points at
no job, a directory another trainer holds, a plugin that cannot be imported, a full disk, a
signal) before torch and TorchRL are imported. Five parts:

**Finding the job a command line means.** ``resume=<job dir>`` is the short form of
``hydra.run.dir=<job dir> resume=true`` (:func:`expand_resume`). ``resume=true`` continues the job
directory it is pointed at and nothing else: with no ``hydra.run.dir`` (``hydra.sweep.dir`` for
``-m``) the directory would be a new, timestamped one, and a directory that holds no job (no
``config.yaml``, no checkpoint) would be a silent fresh start; both are one line instead
(:func:`resume_error`), naming where the job was looked for and the latest interrupted job under
``outputs/`` with the command that resumes it. ``resume=auto`` is the batch scheduler's form: one
command for the first start and every requeue (resume the job if there is one, start it if not).
A job directory holds plain files only (:func:`link_error`): one copied from elsewhere could
otherwise make a tool read or write outside it through a link.

**One trainer per job directory.** Two processes training into one job directory (a double
launch, or a requeued Slurm job that starts while its predecessor is still being killed)
interleave their checkpoints, replay buffer and ``evaluations.csv`` rows, and nothing afterwards
can tell. ``fcntl.flock`` on ``<job dir>/trainer.lock`` is held (:func:`hold`) from before anything
in the directory is read or written until the run ends; the kernel releases it when the process
dies, however it dies, so a SIGKILLed or OOM-killed run never leaves a stale lock. The file keeps
the holder's host, pid and start time for the message a second trainer exits with; it is never
deleted (deleting a lock file lets a third process lock a new file while the second still holds
the old one). Network file systems: NFSv4 (and NFSv3 with ``lockd``) emulates ``flock`` with
byte-range locks that every client sees; a client that dies keeps its lock until the server's
lease expires (about 90 s by default), after which a requeued job can take it. Lustre supports it
across nodes only when mounted with ``-o flock`` (``localflock`` locks per node; without either,
``flock`` fails); GPFS locks across nodes; BeeGFS only with global file locks enabled. Where the
file system refuses ``flock`` the run warns and continues unlocked.

**User code a config names.** ``plugins: [my_pkg, ...]`` are imported (:func:`load_plugins`)
before a config is validated, by ``run.py``, ``evaluate.py`` and ``report.py`` alike (each reads
the list from the config it works on, a run directory's ``config.yaml`` included), so code that
registers itself (a method with :func:`absmask_rl.methods.register_method`, a distractor kind with
:func:`absmask_rl.envs.distractors.family.register_kind`, a Gymnasium id with ``gymnasium.register``)
is registered wherever the run is read. Classes named by import path (``mask._target_``,
``distractors.uncontrollable: my_pkg.Kind``) are imported where they are used. Where from: the
import path the user's environment gives (the installed packages, ``PYTHONPATH``). Nothing here
puts the current directory or a run's directory on ``sys.path``: a run directory is data, often
downloaded from someone else, and its ``config.yaml`` names these modules, so importing them from
where the run lies would run the data's code.

**Files a crash cannot leave half-written.** Every run-directory file that is rewritten
(``summary.json``, ``config.yaml``, the CSV logs cut back on resume, the replay buffer's metadata,
a checkpoint's files before their commit) goes through :func:`write_bytes`: the new content goes to
a temporary file in the same directory (created with ``O_EXCL``, so never through a link), is
``fsync``-ed, and ``os.replace`` puts it in place (a rename within a file system is atomic, and
replaces a link itself, never what it points at), then the directory is ``fsync``-ed. A crash at
any point leaves the previous version or the new one; the temporary file of a write that failed is
removed. A write that fails for want of space (``ENOSPC``, or ``EDQUOT`` over a quota) raises
:class:`DiskFullError`, which names the path, the bytes it needed and the remedy; ``run.py`` exits
with :data:`DISK_FULL_EXIT` on it.

**Signals stop a run cleanly**: the loop finishes the current step, checkpoints and exits. A
cluster scheduler sends a signal before it kills a job: Slurm SIGTERM on ``scancel``, a preemption
or ``scontrol requeue``, and the job's ``--signal`` (SIGUSR2 under submitit, often SIGUSR1 in
hand-written ``sbatch`` scripts) ahead of its time limit; Ctrl-C sends SIGINT. The handler only
records the signal; the training loop calls :func:`check_signals` after every collected batch and
raises :class:`Interrupted`, so the checkpoint is written between steps, never in the middle of
one. A second SIGINT raises ``KeyboardInterrupt`` at once (exit without a checkpoint), except while
a checkpoint or the summaries are being committed (:func:`shielded`): there every signal is logged
and ignored until the commit is on disk, since Slurm's ``scancel`` and a user's second Ctrl-C both
send a second signal, and a kill in the middle of that write would lose the frames since the
previous checkpoint (Slurm's SIGKILL, which no process can ignore, still ends it). A handler that
was installed before the run (submitit's: on SIGUSR2 it pickles the job, calls ``scontrol
requeue`` and exits) would otherwise run in the middle of an update and lose everything since the
last periodic checkpoint. It is deferred instead: :meth:`Interrupted.hand_over` calls it once the
checkpoint is on disk (``run.py`` does), so the requeued job resumes from the signal's frame.
Exit codes (``run.py``): 0 completed, 1 failed, 2 bad config or unreadable checkpoint,
``128 + signal`` interrupted (130 for SIGINT, 143 for SIGTERM, 138 / 140 for SIGUSR1 / SIGUSR2),
the shell's convention for a process stopped by a signal.
"""

from __future__ import annotations

import errno
import fcntl
import importlib
import json
import logging
import math
import os
import re
import shlex
import shutil
import signal
import socket
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from types import FrameType

log = logging.getLogger(__name__)

JOB_FILES = ("config.yaml", "job_state.pt")  # what a job's directory (or a seed's) holds once started
JOB_EXISTS = (
    "{job_dir} holds a job already: resume=true continues it, another hydra.run.dir starts anew, "
    "overwrite=true trains over it"
)
SWEEP_EXISTS = (
    "{sweep_dir} holds the jobs of a sweep already ({n}): resume=true continues them, another "
    "hydra.sweep.dir starts anew, overwrite=true trains over them"
)
OWN_LINKS = ("wandb",)  # wandb's own directory, where wandb itself makes links (latest-run)
SEED_DIR = re.compile(r"seed\d+")  # a seed batch's run directories (train.seed_run_dirs)
LOCK_FILE = "trainer.lock"
_NO_FLOCK = {errno.ENOLCK, errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP}
HOW_TO_IMPORT = (
    "install its package (pip install -e <its project>) or put its directory on PYTHONPATH "
    "(PYTHONPATH=<dir> python ...); the current directory and a run's directory are never searched"
)
DISK_FULL_EXIT = 3
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2)


# -- the job a command line means -------------------------------------------------------------


def _unquoted(value: str) -> str:
    """A value as Hydra's override grammar reads it: ``'a b'`` and ``"a b"`` are ``a b`` (with
    ``\\'`` and ``\\"`` unescaped inside), so a quoted ``hydra.run.dir`` means one directory to
    training, the pre-checks and resume alike."""
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1].replace("\\" + value[0], value[0])
    return value


def _value(argv: Sequence[str], key: str, raw: bool = False) -> str | None:
    found = None
    for a in argv:
        if a.lstrip("+").startswith(f"{key}="):
            found = a.split("=", 1)[1]
    return found if raw or found is None else _unquoted(found)


def _dir_key(argv: Sequence[str]) -> str:
    return "hydra.sweep.dir" if is_multirun(argv) else "hydra.run.dir"


def is_multirun(argv: Sequence[str]) -> bool:
    return any(a in ("-m", "--multirun") for a in argv)


def linked_path(directory: Path) -> Path | None:
    """The first symbolic link inside ``directory`` (files and folders, dangling or not), or
    ``None``. wandb's own folder is passed over where the logger puts it, in the job directory and
    in each ``seed<s>/`` of a seed batch: wandb links its latest run and its core log there, and
    no tool of the stack reads that folder."""
    top = Path(directory)
    for root, dirs, files in os.walk(directory):
        here = Path(root)
        run_dir = here == top or (here.parent == top and SEED_DIR.fullmatch(here.name) is not None)
        dirs[:] = [d for d in dirs if not (run_dir and d in OWN_LINKS)]
        for name in sorted([*dirs, *files]):
            if (Path(root) / name).is_symlink():
                return Path(root) / name
    return None


def open_plain(path: Path, flags: int, refused: type[Exception]) -> int:
    """``os.open(path, flags)`` never through a link: a link is ``refused``, in one line."""
    try:
        return os.open(path, flags | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        if e.errno != errno.ELOOP:
            raise
        raise refused(f"{path} is a symbolic link; a job directory holds plain files only") from None


def link_error(directory: Path) -> str | None:
    """The one line that refuses a job directory with a link in it, or ``None``."""
    link = linked_path(directory) if Path(directory).is_dir() else None
    if link is None:
        return None
    return (
        f"{link} is a symbolic link; a job directory holds plain files only, and no tool follows a "
        "link out of one (replace it by the file it points at, or remove it)"
    )


def expand_resume(argv: Sequence[str]) -> list[str]:
    """``resume=<path>`` (anything but true/false/auto) -> ``hydra.run.dir=<path> resume=true``
    (``hydra.sweep.dir`` with ``-m``); other arguments unchanged."""
    value = _value(argv, "resume", raw=True)
    if value is None or _unquoted(value).lower() in ("true", "false", "auto"):
        return list(argv)
    key = _dir_key(argv)
    kept = [a for a in argv if not a.lstrip("+").startswith(("resume=", f"{key}="))]
    return [*kept, f"{key}={value}", "resume=true"]


def holds_job(directory: Path) -> bool:
    """Whether ``directory`` is a job that started: its (or a seed's) ``config.yaml`` or checkpoint."""
    d = Path(directory)
    return any(os.path.lexists(d / f) for f in JOB_FILES) or any(d.glob("seed*/config.yaml"))


def seed_statuses(job: Path) -> list[str | None]:
    """The ``summary.json`` status of each seed of the job in ``job`` (a single run, or the
    ``seed<s>/`` of a batch: those with a ``config.yaml``); ``None`` for a seed with none yet (a
    SIGKILL), a damaged one, or a link, which is never followed."""
    job = Path(job)
    seeds = (
        [job] if (job / "config.yaml").exists() else [c.parent for c in sorted(job.glob("seed*/config.yaml"))]
    )
    statuses: list[str | None] = []
    for seed in seeds:
        summary = seed / "summary.json"
        try:
            if seed.is_symlink() or summary.is_symlink():
                raise OSError(f"{summary} is a link")
            statuses.append(json.loads(summary.read_text()).get("status"))
        except (OSError, ValueError, AttributeError):
            statuses.append(None)
    return statuses


def latest_interrupted(outputs: Path = Path("outputs")) -> Path | None:
    """The most recently checkpointed job under ``outputs`` that did not complete (a seed's
    summary missing or not ``completed``/``diverged``) and that no trainer holds (a running job is
    not one to resume), or ``None``."""
    found: list[tuple[float, Path]] = []
    for root, dirs, files in os.walk(outputs):
        dirs[:] = [d for d in dirs if d not in (".hydra", "replay", "wandb", "report", "evaluate")]
        if "job_state.pt" not in files:
            continue
        job = Path(root)
        statuses = seed_statuses(job)
        if not (statuses and all(s in ("completed", "diverged") for s in statuses) or is_held(job)):
            found.append(((job / "job_state.pt").stat().st_mtime, job))
    return max(found)[1] if found else None


def pasteable(*argv: str) -> str:
    """A printed command, quoted for a POSIX shell, that works where it was printed: with this
    process's ``PYTHONPATH`` in front when one is set (where a run's plugins came from)."""
    path = os.environ.get("PYTHONPATH")
    return (f"PYTHONPATH={shlex.quote(path)} " if path else "") + shlex.join(argv)


def resume_command(overrides: Sequence[str], job_dir: Path) -> str:
    """The command that continues the job in ``job_dir``: its own overrides (a sweep job's
    included), its directory and ``resume=true``, quoted for a POSIX shell."""
    own = {"resume", "hydra.run.dir", "overwrite"}
    kept = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in own]
    return pasteable("absmask-run", *kept, f"hydra.run.dir={job_dir}", "resume=true")


def saved_overrides(job_dir: Path) -> list[str]:
    """The command-line overrides of the job's last launch, as Hydra saved them
    (``.hydra/overrides.yaml``), for the command a hint prints: read as data (a list of strings,
    never through a link), ``[]`` where there is none."""
    import yaml  # PyYAML, Hydra's own dependency: imported for this hint only

    try:
        with os.fdopen(open_plain(Path(job_dir) / ".hydra" / "overrides.yaml", os.O_RDONLY, OSError)) as f:
            loaded = yaml.safe_load(f)
    except (OSError, ValueError, yaml.YAMLError):
        return []
    return list(loaded) if isinstance(loaded, list) and all(isinstance(o, str) for o in loaded) else []


def resume_error(argv: Sequence[str]) -> str | None:
    """The one line that refuses a ``resume=true`` pointing at no job, or ``None``."""
    if (_value(argv, "resume") or "false").lower() != "true":
        return None
    key, latest = _dir_key(argv), latest_interrupted()
    directory = _value(argv, key)
    hint = "; there is no interrupted job under outputs/"
    if latest is not None:
        command = resume_command(saved_overrides(latest), latest)
        hint = f"; the latest interrupted job under outputs/ is {latest} ({command})"
    if directory is None:
        return (
            f"resume=true needs the job's directory: resume=<job dir>, or {key}=<job dir> resume=true{hint}"
        )
    if is_multirun(argv):
        if not Path(directory).is_dir():
            return f"resume=true: {key}={directory} does not exist, so there is no sweep to resume{hint}"
        return None  # each job of the sweep: resumed, or started if it never did
    if not holds_job(Path(directory)):
        what = (
            "does not exist"
            if not Path(directory).exists()
            else "holds no job (no config.yaml, no checkpoint)"
        )
        return f"resume=true: {key}={directory} {what}{hint}"
    return None


def unwritable_error(argv: Sequence[str]) -> str | None:
    """The one line that refuses a run directory this user cannot create or write (before Hydra
    tries and fails with a traceback), or ``None``."""
    key = _dir_key(argv)
    given = _value(argv, key)
    directory = Path(given if given is not None and "${" not in given else "outputs").absolute()
    existing = directory
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    target = existing if existing.is_dir() else existing.parent
    # what Hydra will do, tried and undone: access() says yes to root on a read-only mount
    with suppress(OSError):
        os.rmdir(tempfile.mkdtemp(prefix=".writable-", dir=target))
        if existing.is_dir():
            return None
    where = f"{key}={given}" if given is not None else f"the default run directory under {directory}"
    why = f"{existing} is a file" if not existing.is_dir() else f"{target} is not writable here"
    return f"{where} cannot be written ({why}): choose another with {key}=<dir>"


def exists_error(argv: Sequence[str]) -> str | None:
    """The one line that refuses a fresh run (no ``resume``, no ``overwrite=true``) pointed at a
    directory that holds a job, before Hydra writes into it; or ``None``. A directory a running
    trainer holds is left to the lock's own line, which names it. A fresh sweep is refused so
    when its ``hydra.sweep.dir`` holds the jobs of one (each would be refused alone)."""
    if (_value(argv, "resume") or "false").lower() != "false":
        return None
    if (_value(argv, "overwrite") or "false").lower() == "true":
        return None
    sweep = _value(argv, "hydra.sweep.dir") if is_multirun(argv) else None
    if sweep is not None and "${" not in sweep and Path(sweep).is_dir():
        held = [
            d for d in sorted(Path(sweep).iterdir()) if d.is_dir() and not d.is_symlink() and holds_job(d)
        ]
        if held:
            return SWEEP_EXISTS.format(sweep_dir=sweep, n=len(held))
    directory = job_dir_of(argv)  # None for a sweep
    if directory is None or not holds_job(directory):
        return None
    return None if is_held(directory) else JOB_EXISTS.format(job_dir=directory)


def job_dir_of(argv: Sequence[str]) -> Path | None:
    """The directory a single run's command line names (``hydra.run.dir``), or ``None`` (a sweep,
    or Hydra's timestamped default)."""
    directory = _value(argv, "hydra.run.dir")
    if directory is None or "${" in directory or is_multirun(argv):
        return None
    return Path(directory)


# -- one trainer per job directory ------------------------------------------------------------


class JobLockedError(RuntimeError):
    """Another process holds the job directory's lock; the message names it."""


def is_held(job_dir: Path) -> bool:
    """Whether a live process holds ``job_dir``'s trainer lock (a running job, not an interrupted
    one): a shared lock is tried and released at once; a directory without the file, or a file
    system without ``flock``, is not held."""
    try:
        fd = os.open(Path(job_dir) / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # releases the shared lock, if taken
    return False


@contextmanager
def hold(job_dir: Path) -> Iterator[None]:
    """Hold ``job_dir``'s trainer lock inside the block; :class:`JobLockedError` at once if
    another process holds it (nothing in the directory is changed then)."""
    path = Path(job_dir) / LOCK_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    # never through a link: the holder's line would be written where it points
    fd = open_plain(path, os.O_RDWR | os.O_CREAT, JobLockedError)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = path.read_text().strip() or "an unknown process"  # host, pid and start time
            raise JobLockedError(
                f"{job_dir} is being trained by {holder}; a job directory takes one trainer at a "
                "time (wait for it to end, or stop it, then resume=true)"
            ) from None
        except OSError as e:
            if e.errno not in _NO_FLOCK:
                raise
            log.warning("%s: the file system does not support flock (%s); running without the lock", path, e)
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"host {socket.gethostname()} pid {os.getpid()} (since {started})\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


# -- user code a config names -----------------------------------------------------------------


class PluginError(ImportError):
    """A plugin (or a class named by import path) that cannot be imported, in one line."""


def load_plugins(plugins: Iterable[str] | None) -> list[str]:
    """Import every module of ``plugins`` (``None``: none) from the installed packages and
    ``PYTHONPATH``; returns their names."""
    if isinstance(plugins, str) or not all(isinstance(p, str) and p for p in plugins or []):
        raise PluginError(
            f"plugins={plugins!r} is invalid: must be a list of module names, e.g. plugins=[my_pkg]"
        )
    names = list(plugins or [])
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as e:  # a plugin's own error is the user's to see, in one line
            raise PluginError(
                f"plugin {name!r} cannot be imported ({type(e).__name__}: {e}); {HOW_TO_IMPORT}"
            ) from e
    return names


# -- files a crash cannot leave half-written --------------------------------------------------


class DiskFullError(OSError):
    """No space left (or quota exceeded) while writing ``path``; nothing committed is lost."""

    def __init__(self, path: Path, needed: int | None, cause: OSError | None = None) -> None:
        self.path, self.needed = Path(path), needed
        try:
            free: int | None = shutil.disk_usage(self.path.parent).free  # what an unprivileged writer may use
        except OSError:
            free = None
        sizes = [f"{_size(n)} {what}" for n, what in ((needed, "needed"), (free, "free")) if n is not None]
        size = f" ({', '.join(sizes)})" if sizes else ""
        reason = os.strerror(cause.errno) if cause is not None and cause.errno else "No space left on device"
        super().__init__(
            cause.errno if cause is not None else errno.ENOSPC,
            f"{reason} writing {self.path}{size}; nothing committed is lost (the last checkpoint, "
            "if any, is intact): free space (or move the job directory to a larger disk), then rerun "
            "with resume=true",
        )

    def __str__(self) -> str:
        return self.strerror or super().__str__()


def _size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    exponent = min(int(math.log(n, 1024)), 3)
    return f"{n / 1024**exponent:.1f} {('KiB', 'MiB', 'GiB')[exponent - 1]}"


def as_disk_full(error: BaseException, where: Path) -> DiskFullError | None:
    """``error`` as a :class:`DiskFullError` naming the file it failed on (``where`` when it names
    none) and the bytes needed when known (a replay buffer's reservation says them), if it is, or
    was raised from (libraries wrap it), a full disk; else ``None``."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, DiskFullError):
            return error
        if isinstance(error, OSError) and error.errno in NO_SPACE:
            return DiskFullError(error.filename or where, getattr(error, "needed", None), error)
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None


@contextmanager
def disk_full_named(where: Path) -> Iterator[None]:
    """Inside, a full disk however a library wraps it is a :class:`DiskFullError` naming ``where``
    (or the file it failed on)."""
    try:
        yield
    except Exception as e:
        full = as_disk_full(e, where)
        if full is None or full is e:
            raise
        raise full from e


def fsync_paths(paths: Iterable[Path]) -> None:
    """``fsync`` each of ``paths`` (files, never through a link, or directories: their entries)."""
    for path in dict.fromkeys(Path(p) for p in paths):
        fd = os.open(path, os.O_RDONLY | (0 if path.is_dir() else os.O_NOFOLLOW))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_bytes(path: Path, data: bytes, sync_directory: bool = True) -> None:
    """Replace ``path`` by ``data`` atomically and durably (see the module docstring);
    ``sync_directory=False``: the caller ``fsync``-s the directory after its other renames."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with open(fd, "wb") as f:
            os.fchmod(fd, 0o644)  # mkstemp's 0600 would hide the file from a group's readers
            f.write(data)
            f.flush()
            os.fsync(fd)
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError) and e.errno in NO_SPACE:
            raise DiskFullError(path, len(data), e) from e
        raise
    if sync_directory:
        fsync_paths([path.parent])


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode())


# -- signals stop a run cleanly ---------------------------------------------------------------

_received: list[int] = []
_previous: dict[int, Callable | int | None] = {}
_shielding: list[bool] = []


class Interrupted(Exception):
    """A signal arrived; ``exit_code`` is ``128 + signal``; ``previous_handler`` is the Python
    handler the run displaced for that signal (or ``None``)."""

    def __init__(self, signum: int, previous_handler: Callable | None = None) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        self.previous_handler = previous_handler
        super().__init__(f"interrupted by {signal.Signals(signum).name}")

    def hand_over(self) -> None:
        """Run the displaced handler now that the checkpoint is written (submitit's requeue,
        which exits); a no-op when there was none."""
        if self.previous_handler is not None:
            self.previous_handler(self.signum, None)


def _on_signal(signum: int, frame: FrameType | None) -> None:
    if _shielding:
        log.warning(
            "%s while a checkpoint is committed: ignored until it is on disk", signal.Signals(signum).name
        )
        if not _received:
            _received.append(signum)
        return
    if signum == signal.SIGINT and _received:
        raise KeyboardInterrupt("second SIGINT: stopping at once, without a checkpoint")
    _received.append(signum)


@contextmanager
def handling_signals() -> Iterator[None]:
    """Install the handlers for the duration of a training run (the previous ones come back)."""
    _previous.clear()
    _previous.update({s: signal.signal(s, _on_signal) for s in SIGNALS})
    _received.clear()
    try:
        yield
    finally:
        for s, handler in _previous.items():
            signal.signal(s, handler)
        _received.clear()


@contextmanager
def shielded() -> Iterator[None]:
    """Inside (a checkpoint's or the summaries' commit), a signal is logged and does nothing
    more; outside :func:`handling_signals` the signals are not ours to defer, and this does nothing."""
    _shielding.append(True)
    try:
        yield
    finally:
        _shielding.pop()


def ignore_while_exiting() -> None:
    """The run is committed and the process is exiting with ``128 + signal``: a further signal
    (a second Ctrl-C, ``scancel``'s) changes nothing, so it is ignored rather than let the
    default action kill the process with another exit status halfway through its exit."""
    for s in SIGNALS:
        signal.signal(s, signal.SIG_IGN)


def check_signals() -> None:
    """Raise :class:`Interrupted` if a signal arrived since the run started."""
    if _received:
        signum = _received[0]
        previous = _previous.get(signum)
        raise Interrupted(signum, previous if callable(previous) and signum != signal.SIGINT else None)
