"""A scheduler's signal is recorded, not acted on mid-step; a handler the run displaced
(submitit's requeue on SIGUSR2) runs only when ``hand_over`` is called after the checkpoint."""

from __future__ import annotations

import os
import signal

import pytest

from absmask_rl.run import jobs


@pytest.mark.parametrize("signum", [signal.SIGUSR1, signal.SIGUSR2, signal.SIGTERM])
def test_a_displaced_handler_runs_only_after_the_checkpoint(signum):
    calls: list[int] = []
    previous = signal.signal(signum, lambda s, frame: calls.append(s))
    try:
        with pytest.raises(jobs.Interrupted) as info, jobs.handling_signals():
            jobs.check_signals()
            os.kill(os.getpid(), signum)
            assert calls == []  # recorded only: the step goes on
            jobs.check_signals()
        assert info.value.exit_code == 128 + signum and calls == []
        assert signal.getsignal(signum) is not jobs._on_signal  # the displaced handler is back
        info.value.hand_over()
        assert calls == [signum]
    finally:
        signal.signal(signum, previous)


def test_without_a_displaced_handler_hand_over_does_nothing():
    with pytest.raises(jobs.Interrupted) as info, jobs.handling_signals():
        os.kill(os.getpid(), signal.SIGUSR2)
        jobs.check_signals()
    assert info.value.previous_handler is None and info.value.exit_code == 140
    info.value.hand_over()
