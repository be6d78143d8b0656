"""Memory that does not grow with the length of a run: real seed-batched SAC runs whose peak
resident set must not depend on how many updates a training-log row averages.

Why a peak-RSS comparison of two real processes: the growth this guards against was not in
Python objects (``tracemalloc`` cannot see it) but in the C heap, where every small tensor kept
from one update to the next pinned pages among the update's large temporaries. Two runs that
differ only in ``log_interval`` do the same work; before the fix the one averaging 600 updates
per row peaked 285 MB higher (897 vs 612 MB) than the one averaging 50.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from absmask_rl.run.monitor import RunningMeans
from tests.conftest import ROOT, SCRIPT_ENV

UPDATES = 600
LONG_RUN = [
    "task=cheetah-run",
    "mask=critic",
    "batch_seeds=2",
    "num_threads=1",
    f"total_frames={UPDATES + 100}",
    "algo.learning_starts=100",
    "eval.interval=100000",  # one evaluation, at the end
    "eval.episodes=1",
    "eval.max_steps=10",
    "logger=none",
]


def peak_rss_mb(args: list[str], cwd: Path) -> float:
    """Peak resident set of one ``run.py`` process (its own, from ``wait4``), in MB."""
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "run.py"), *args],
        cwd=cwd,
        env=SCRIPT_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    stderr = proc.stderr.read()
    proc.stderr.close()
    assert proc.returncode == 0, stderr[-3000:]
    return usage.ru_maxrss / 1024


@pytest.mark.slow
def test_peak_memory_does_not_depend_on_the_log_interval(tmp_path):
    often = peak_rss_mb([*LONG_RUN, "log_interval=50", f"hydra.run.dir={tmp_path / 'often'}"], tmp_path)
    rarely = peak_rss_mb(
        [*LONG_RUN, f"log_interval={10 * UPDATES}", f"hydra.run.dir={tmp_path / 'rarely'}"], tmp_path
    )
    assert rarely - often < 40, f"peak RSS {rarely:.0f} MB averaging {UPDATES} updates vs {often:.0f} MB"


def test_running_means_are_the_per_seed_means_of_the_updates_and_restart_after_a_pop():
    means = RunningMeans()
    updates = [TensorDict(loss=torch.randn(3), alpha=torch.rand(3), batch_size=[3]) for _ in range(7)]
    for u in updates:
        means.add(u)
    popped = means.pop()
    for key in ("loss", "alpha"):
        expected = torch.stack([u[key] for u in updates]).double().mean(0)
        torch.testing.assert_close(torch.tensor(popped[key], dtype=torch.float64), expected)
    assert means.pop() == {}
    means.add(updates[0])
    assert means.pop()["loss"] == updates[0]["loss"].double().tolist()
