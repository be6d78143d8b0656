"""One trainer per job directory: a second ``run.py`` on a running job's directory exits 2 with one
line naming the holder and touches nothing; once the holder is SIGKILLed, ``resume=true`` gets the
lock. Real runs; the first is frozen with SIGSTOP while its files are compared."""

from __future__ import annotations

import json
import os
import signal
import socket
from pathlib import Path

import pytest

from absmask_rl.run.jobs import LOCK_FILE
from tests.conftest import run_script, run_without_traceback
from tests.test_resume import CASES, start, wait_for_checkpoint


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_a_second_trainer_exits_2_naming_the_holder_and_the_lock_outlives_a_sigkill(tmp_path):
    args = [*CASES["sac"], "batch_seeds=2"]
    job = tmp_path / "job"
    first = start([*args, f"hydra.run.dir={job}"], tmp_path, tmp_path / "first.log")
    try:
        wait_for_checkpoint(job, 250, first)
        os.kill(first.pid, signal.SIGSTOP)  # its files hold still while the second one tries
        before = snapshot(job)
        second = run_without_traceback([*args, f"hydra.run.dir={job}"], tmp_path)
        after = snapshot(job)
        assert second.returncode == 2, second.stderr[-2000:]
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1, second.stderr
        assert lines[0].startswith("error: ") and f"pid {first.pid}" in lines[0]
        assert f"host {socket.gethostname()}" in lines[0]
        assert after == before  # byte for byte, Hydra's own .hydra/ files included
    finally:
        first.kill()  # SIGKILL (also of a stopped process)
        first.wait()
    assert (job / LOCK_FILE).exists()  # left behind, but the kernel released the lock
    resumed = run_script("run.py", [*args, "resume=true", f"hydra.run.dir={job}"], tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    for seed in (0, 1):
        summary = json.loads((job / f"seed{seed}" / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["frames"] == 750
