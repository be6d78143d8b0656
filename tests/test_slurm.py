"""Sweeps on a real one-node Slurm cluster (``scripts/local_slurm.sh``) through Hydra's submitit
launcher: a sweep that completes and reports, a failing job that does not stop the others, a
requeued (preempted) job that continues exactly.

Marked ``slurm``: ``python -m pytest -m slurm`` brings the cluster up (installing Debian's
packages when run as root) and takes it down at the end.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, SCRIPT_ENV, TINY, run_script
from tests.test_resume import CASES, rows

pytestmark = pytest.mark.slurm

CLUSTER = ROOT / "scripts" / "local_slurm.sh"
SLURM = ["hydra/launcher=slurm", "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=3"]


@pytest.fixture(scope="module")
def slurm_env(tmp_path_factory) -> dict[str, str]:
    scratch = tmp_path_factory.mktemp("slurm")
    env = {**os.environ, "LOCAL_SLURM_DIR": str(scratch)}
    up = subprocess.run(["bash", str(CLUSTER), "up"], env=env, capture_output=True, text=True, timeout=300)
    assert up.returncode == 0, up.stderr
    yield {"SLURM_CONF": str(scratch / "slurm.conf")}
    subprocess.run(["bash", str(CLUSTER), "down"], env=env, capture_output=True, text=True, timeout=120)


def sweep(args: list[str], cwd: Path, slurm_env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "run.py"), "-m", *SLURM, *args],
        cwd=cwd,
        env={**SCRIPT_ENV, **slurm_env},
        capture_output=True,
        text=True,
        timeout=900,
    )


def test_a_sweep_completes_and_reports(tmp_path, slurm_env):
    out = tmp_path / "sweep"
    args = ["task=reacher-hard", "mask=none,critic", "seed=0,1", *TINY, "resume=true"]
    args.append(f"hydra.sweep.dir={out}")
    proc = sweep(args, tmp_path, slurm_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summaries = sorted(out.rglob("summary.json"))
    assert len(summaries) == 4
    assert all(json.loads(p.read_text())["status"] == "completed" for p in summaries)
    report = run_script("report.py", [str(out)], tmp_path)
    assert report.returncode == 0, report.stderr[-3000:]
    for name in ("figure1_sac.png", "returns.csv", "report.md"):
        assert (out / "report" / name).exists(), name


def test_a_failing_job_does_not_stop_the_others(tmp_path, slurm_env):
    out = tmp_path / "sweep"
    proc = sweep(["task=reacher-hard", "seed=0,-1", *TINY, f"hydra.sweep.dir={out}"], tmp_path, slurm_env)
    assert proc.returncode == 1, proc.stderr[-3000:]
    (summary,) = out.rglob("summary.json")
    assert json.loads(summary.read_text())["status"] == "completed"
    report = run_script("report.py", [str(out)], tmp_path)
    assert report.returncode == 0, report.stderr[-3000:]
    assert "no summary.json" in (out / "report" / "report.md").read_text()


LONGER = [*CASES["sac"], "seed=0"]  # reacher-hard, 3000 frames, evaluations every 1000


def test_a_requeued_job_continues_from_its_checkpoint_exactly(tmp_path, slurm_env):
    """``scontrol requeue`` after the first checkpoint, as a preempting scheduler does: Slurm
    SIGTERMs the job mid-episode, it checkpoints, waits in the queue (Slurm's requeue delay, about
    2 min) and runs again with the same overrides; ``resume=true`` continues the same episode, and
    its ``evaluations.csv`` equals an uninterrupted run's in every column but the wall time."""
    reference = run_script("run.py", [*LONGER, f"hydra.run.dir={tmp_path / 'reference'}"], tmp_path)
    assert reference.returncode == 0, reference.stderr[-3000:]
    out = tmp_path / "sweep"
    run_dir = out / "0_sac_reacher-hard_critic_seed0"
    launcher = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / "run.py"),
            "-m",
            *SLURM,
            *LONGER,
            "resume=true",
            f"hydra.sweep.dir={out}",
        ],
        cwd=tmp_path,
        env={**SCRIPT_ENV, **slurm_env},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 300
    while not (run_dir / "job_state.pt").exists():
        assert time.monotonic() < deadline and launcher.poll() is None, "no checkpoint"
        time.sleep(0.5)
    env = {**os.environ, **slurm_env}
    (job,) = subprocess.run(
        ["squeue", "-h", "-o", "%i"], env=env, capture_output=True, text=True
    ).stdout.split()
    subprocess.run(["scontrol", "requeue", job], env=env, check=True, timeout=60)
    output, _ = launcher.communicate(timeout=900)
    assert launcher.returncode == 0, output[-3000:]
    log = (run_dir / "run.log").read_text()
    assert "interrupted by SIGTERM" in log and "resumed" in log
    assert rows(run_dir) == rows(tmp_path / "reference")
