"""Files a crash cannot leave half-written, and a full disk that is one error you can act on.

Every run-directory file that is rewritten (``summary.json``, ``config.yaml``, the CSV logs cut
back on resume, the replay buffer's metadata) goes through :func:`write_bytes`: the new content
goes to a temporary file in the same directory, is ``fsync``-ed, and ``os.replace`` puts it in
place (a rename within a file system is atomic), then the directory is ``fsync``-ed. A crash at
any point leaves the previous version or the new one, never an empty or partial file; the
temporary file of a write that failed is removed.

A write that fails for want of space (``ENOSPC``, or ``EDQUOT`` over a quota) raises
:class:`DiskFullError`, which names the path, the bytes it needed and the remedy; ``run.py``
exits with :data:`DISK_FULL_EXIT` on it.
"""

from __future__ import annotations

import errno
import math
import os
import tempfile
from pathlib import Path

DISK_FULL_EXIT = 3
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(OSError):
    """No space left (or quota exceeded) while writing ``path``; nothing committed is lost."""

    def __init__(self, path: Path, needed: int | None, cause: OSError | None = None) -> None:
        self.path, self.needed = Path(path), needed
        free = free_bytes(self.path.parent)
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


def free_bytes(directory: Path) -> int | None:
    """Bytes an unprivileged writer may still use on ``directory``'s file system."""
    try:
        st = os.statvfs(directory)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def _no_space_cause(error: BaseException | None) -> OSError | None:
    """The ``ENOSPC`` / ``EDQUOT`` error ``error`` is or was raised from (libraries wrap it)."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, OSError) and error.errno in NO_SPACE:
            return error
        error = error.__cause__ or error.__context__
    return None


def is_disk_full(error: BaseException) -> bool:
    return _no_space_cause(error) is not None


def as_disk_full(error: BaseException, where: Path) -> DiskFullError | None:
    """``error`` as a :class:`DiskFullError` naming the file it failed on (``where`` when it names
    none) and the bytes needed when known, if it is a full disk; else ``None``."""
    if isinstance(error, DiskFullError):
        return error
    cause = _no_space_cause(error)
    if cause is None:
        return None
    return DiskFullError(cause.filename or where, getattr(cause, "needed", None), cause)


def sync_directory(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_all(fd: int, data: bytes) -> None:
    """All of ``data`` to the open file ``fd``, then ``fsync``: on disk when this returns."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]
    os.fsync(fd)


def write_bytes(path: Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically and durably (see the module docstring)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        try:
            os.fchmod(fd, 0o644)  # mkstemp's 0600 would hide the file from a group's readers
            write_all(fd, data)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError) and e.errno in NO_SPACE:
            raise DiskFullError(path, len(data), e) from e
        raise
    sync_directory(path.parent)


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode())
