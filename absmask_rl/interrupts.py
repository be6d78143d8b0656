"""SIGTERM and SIGINT stop a run cleanly: the loop finishes the current step, checkpoints and exits.

A cluster scheduler (Slurm) sends SIGTERM before it kills a job, and Ctrl-C sends SIGINT. The
handler only records the signal; the training loop calls :func:`check` after every collected batch
and raises :class:`Interrupted`, so the checkpoint is written between steps, never in the middle of
one. A second SIGINT raises ``KeyboardInterrupt`` at once (exit without a checkpoint).

Exit codes (``run.py``): 0 completed, 1 failed, 2 bad config or unreadable checkpoint,
``128 + signal`` interrupted (130 for SIGINT, 143 for SIGTERM), the shell's convention for a
process stopped by a signal.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

SIGNALS = (signal.SIGTERM, signal.SIGINT)

_received: list[int] = []


class Interrupted(Exception):
    """A SIGTERM or SIGINT arrived; ``exit_code`` is ``128 + signal``."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


def _handle(signum: int, frame: FrameType | None) -> None:
    if signum == signal.SIGINT and _received:
        raise KeyboardInterrupt("second SIGINT: stopping at once, without a checkpoint")
    _received.append(signum)


@contextmanager
def handling() -> Iterator[None]:
    """Install the handlers for the duration of a training run (the previous ones come back)."""
    previous = {s: signal.signal(s, _handle) for s in SIGNALS}
    _received.clear()
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _received.clear()


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived since the run started."""
    if _received:
        raise Interrupted(_received[0])
