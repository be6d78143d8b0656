"""Finding the job a ``resume`` means, before Hydra makes a directory or torch is imported.

``resume=<job dir>`` is the short form of ``hydra.run.dir=<job dir> resume=true``
(:func:`expand_resume`). ``resume=true`` on the command line continues the job directory it is
pointed at and nothing else: with no ``hydra.run.dir`` (``hydra.sweep.dir`` for ``-m``) the
directory would be a new, timestamped one, and a directory that holds no job (no ``config.yaml``,
no checkpoint) would be a silent fresh start; both are one line instead (:func:`resume_error`),
naming where the job was looked for and the latest interrupted job under ``outputs/`` with the
command that resumes it. ``resume=auto`` is the batch scheduler's form: one command for the
first start and every requeue (resume the job if there is one, start it if not).
Only the standard library here: these answers come before the heavy imports.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from absmask_rl.run.job_lock import is_held

JOB_FILES = ("config.yaml", "job_state.pt")  # what a job's directory (or a seed's) holds once started
JOB_EXISTS = (
    "{job_dir} holds a job already: resume=true continues it, another hydra.run.dir starts anew, "
    "overwrite=true trains over it"
)
OWN_LINKS = ("wandb",)  # wandb's own directory, where wandb itself makes links (latest-run)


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


def linked_path(directory: Path) -> Path | None:
    """The first symbolic link inside ``directory`` (files and folders, dangling or not; wandb's
    own folder aside), or ``None``. A job directory holds plain files only: one copied from
    elsewhere could otherwise make a tool read or write outside it through a link."""
    for root, dirs, files in os.walk(directory):
        dirs[:] = [d for d in dirs if not (root == str(directory) and d in OWN_LINKS)]
        for name in sorted([*dirs, *files]):
            path = Path(root) / name
            if path.is_symlink():
                return path
    return None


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
    """``resume=<path>`` (anything but true/false) -> ``hydra.run.dir=<path> resume=true``
    (``hydra.sweep.dir`` with ``-m``); other arguments unchanged."""
    value = _value(argv, "resume", raw=True)
    if value is None or _unquoted(value).lower() in ("true", "false", "auto"):
        return list(argv)
    key = "hydra.sweep.dir" if is_multirun(argv) else "hydra.run.dir"
    kept = [a for a in argv if not a.lstrip("+").startswith(("resume=", f"{key}="))]
    return [*kept, f"{key}={value}", "resume=true"]


def is_multirun(argv: Sequence[str]) -> bool:
    return any(a in ("-m", "--multirun") for a in argv)


def holds_job(directory: Path) -> bool:
    """Whether ``directory`` is a job that started: its (or a seed's) ``config.yaml`` or checkpoint."""
    d = Path(directory)
    return any(os.path.lexists(d / f) for f in JOB_FILES) or any(d.glob("seed*/config.yaml"))


def latest_interrupted(outputs: Path = Path("outputs")) -> Path | None:
    """The most recently checkpointed job under ``outputs`` that did not complete (a seed's
    summary missing or not ``completed``/``diverged``) and that no trainer holds (a running job is
    not one to resume), or ``None``."""
    best: tuple[float, Path] | None = None
    if not outputs.is_dir():
        return None
    for root, dirs, files in os.walk(outputs):
        dirs[:] = [d for d in dirs if d not in (".hydra", "replay", "wandb", "report", "evaluate")]
        if "job_state.pt" not in files:
            continue
        job = Path(root)
        seeds = [job] if (job / "config.yaml").exists() else [c.parent for c in job.glob("seed*/config.yaml")]
        statuses = []
        for seed in seeds:
            try:
                statuses.append(json.loads((seed / "summary.json").read_text()).get("status"))
            except (OSError, ValueError, AttributeError):
                statuses.append(None)  # none yet (a SIGKILL), or damaged
        if seeds and all(s in ("completed", "diverged") for s in statuses) or is_held(job):
            continue
        mtime = (job / "job_state.pt").stat().st_mtime
        if best is None or mtime > best[0]:
            best = (mtime, job)
    return None if best is None else best[1]


def resume_error(argv: Sequence[str]) -> str | None:
    """The one line that refuses a ``resume=true`` pointing at no job, or ``None``."""
    if (_value(argv, "resume") or "false").lower() != "true":
        return None
    key = "hydra.sweep.dir" if is_multirun(argv) else "hydra.run.dir"
    directory = _value(argv, key)
    latest = latest_interrupted()
    hint = "; there is no interrupted job under outputs/"
    if latest is not None:
        hint = f"; the latest interrupted job under outputs/ is {latest} (python run.py resume={latest})"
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
    key = "hydra.sweep.dir" if is_multirun(argv) else "hydra.run.dir"
    given = _value(argv, key)
    directory = Path(given if given is not None and "${" not in given else "outputs").absolute()
    existing = directory
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    target = existing if existing.is_dir() else existing.parent
    try:  # what Hydra will do, tried and undone: access() says yes to root on a read-only mount
        os.rmdir(tempfile.mkdtemp(prefix=".writable-", dir=target))
        if existing.is_dir():
            return None
    except OSError:
        pass
    where = f"{key}={given}" if given is not None else f"the default run directory under {directory}"
    why = f"{existing} is a file" if not existing.is_dir() else f"{target} is not writable here"
    return f"{where} cannot be written ({why}): choose another with {key}=<dir>"


def exists_error(argv: Sequence[str]) -> str | None:
    """The one line that refuses a fresh run (no ``resume``, no ``overwrite=true``) pointed at a
    directory that holds a job, before Hydra writes into it; or ``None``."""
    if (_value(argv, "resume") or "false").lower() != "false" or is_multirun(argv):
        return None
    if (_value(argv, "overwrite") or "false").lower() == "true":
        return None
    directory = _value(argv, "hydra.run.dir")
    if directory is None or "${" in directory or not holds_job(Path(directory)):
        return None
    if is_held(Path(directory)):  # a running trainer's: the lock's own line names it
        return None
    return JOB_EXISTS.format(job_dir=directory)


def job_dir_of(argv: Sequence[str]) -> Path | None:
    """The directory a single run's command line names (``hydra.run.dir``), or ``None`` (a sweep,
    or Hydra's timestamped default)."""
    directory = _value(argv, "hydra.run.dir")
    if directory is None or "${" in directory or is_multirun(argv):
        return None
    return Path(directory)
