"""One trainer per job directory: an exclusive lock held for the whole run.

Why: two processes training into one job directory (a double launch, or a requeued Slurm job
that starts while its predecessor is still being killed) interleave their checkpoints, replay
buffer and ``evaluations.csv`` rows, and nothing afterwards can tell. ``fcntl.flock`` on
``<job dir>/trainer.lock`` is held from before anything in the directory is read or written
until the run ends; the kernel releases it when the process dies, however it dies, so a
SIGKILLed or OOM-killed run never leaves a stale lock. The file keeps the holder's host, pid and
start time for the message a second trainer exits with; it is never deleted (deleting a lock
file lets a third process lock a new file while the second still holds the old one).

Network file systems: NFSv4 (and NFSv3 with ``lockd``) emulates ``flock`` with byte-range locks
that every client sees; a client that dies keeps its lock until the server's lease expires
(about 90 s by default), after which a requeued job can take it. Lustre supports it across nodes
only when mounted with ``-o flock`` (``localflock`` locks per node; without either, ``flock``
fails); GPFS locks across nodes; BeeGFS only with global file locks enabled. Where the file system
refuses ``flock`` the run warns and continues unlocked.
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_FILE = "trainer.lock"
_UNSUPPORTED = {errno.ENOLCK, errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP}

log = logging.getLogger(__name__)


class JobLockedError(RuntimeError):
    """Another process holds the job directory's lock; the message names it."""


def holder(path: Path) -> str:
    """``host H pid P (since T)`` as the holder wrote it, or ``unknown`` if it has not yet."""
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return text or "an unknown process"


def is_held(job_dir: Path) -> bool:
    """Whether a live process holds ``job_dir``'s trainer lock (a running job, not an interrupted
    one): a shared lock is tried and released at once; a directory without the file, or a file
    system without ``flock``, is not held."""
    path = Path(job_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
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
    try:  # never through a link: the holder's line would be written where it points
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        if e.errno != errno.ELOOP:
            raise
        raise JobLockedError(f"{path} is a symbolic link; a job directory holds plain files only") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise JobLockedError(
                f"{job_dir} is being trained by {holder(path)}; a job directory takes one trainer at a "
                "time (wait for it to end, or stop it, then resume=true)"
            ) from None
        except OSError as e:
            if e.errno not in _UNSUPPORTED:
                raise
            log.warning("%s: the file system does not support flock (%s); running without the lock", path, e)
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"host {socket.gethostname()} pid {os.getpid()} (since {started})\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
