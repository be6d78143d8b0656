"""Signals stop a run cleanly: the loop finishes the current step, checkpoints and exits.

A cluster scheduler sends a signal before it kills a job: Slurm SIGTERM on ``scancel``, a
preemption or ``scontrol requeue``, and the job's ``--signal`` (SIGUSR2 under submitit, often
SIGUSR1 in hand-written ``sbatch`` scripts) ahead of its time limit; Ctrl-C sends SIGINT. The
handler only records the signal; the training loop calls :func:`check` after every collected batch
and raises :class:`Interrupted`, so the checkpoint is written between steps, never in the middle of
one. A second SIGINT raises ``KeyboardInterrupt`` at once (exit without a checkpoint), except while
a checkpoint or the summaries are being committed (:func:`shielded`): there every signal is logged
and ignored until the commit is on disk, since Slurm's ``scancel`` and a user's second Ctrl-C
both send a second signal, and a kill in the middle of that write would lose the frames since
the previous checkpoint (Slurm's SIGKILL, which no process can ignore, still ends it).

A handler that was installed before the run (submitit's: on SIGUSR2 it pickles the job, calls
``scontrol requeue`` and exits) would otherwise run in the middle of an update and lose everything
since the last periodic checkpoint. It is deferred instead: :meth:`Interrupted.hand_over` calls it
once the checkpoint is on disk (``run.py`` does), so the requeued job resumes from the signal's
frame.

Exit codes (``run.py``): 0 completed, 1 failed, 2 bad config or unreadable checkpoint,
``128 + signal`` interrupted (130 for SIGINT, 143 for SIGTERM, 138 / 140 for SIGUSR1 / SIGUSR2),
the shell's convention for a process stopped by a signal.
"""

from __future__ import annotations

import logging
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2)

log = logging.getLogger(__name__)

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


def _handle(signum: int, frame: FrameType | None) -> None:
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
def handling() -> Iterator[None]:
    """Install the handlers for the duration of a training run (the previous ones come back)."""
    _previous.clear()
    _previous.update({s: signal.signal(s, _handle) for s in SIGNALS})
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
    more; outside :func:`handling` the signals are not ours to defer, and this does nothing."""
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


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived since the run started."""
    if _received:
        signum = _received[0]
        previous = _previous.get(signum)
        handler = previous if callable(previous) and signum != signal.SIGINT else None
        raise Interrupted(signum, handler)
