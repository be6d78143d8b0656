"""Sweeps on a real one-node Slurm cluster (``scripts/local_slurm.sh``, with accounting) through
Hydra's submitit launcher: a sweep that completes and reports, a failing job that does not stop
the others, and the three ways a scheduler stops a job (a requeue, as preemption does; the time
limit; ``scancel``), each resumed exactly.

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
from omegaconf import OmegaConf

from tests.conftest import ROOT, SCRIPT_ENV, TINY, run_script
from tests.test_resume import rows

pytestmark = [pytest.mark.slurm, pytest.mark.slow]  # real clusters: never in the fast tier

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
    return run_script("run.py", ["-m", *SLURM, *args], cwd, timeout=900, env=slurm_env)


def test_a_sweep_completes_and_reports(tmp_path, slurm_env):
    out = tmp_path / "sweep"
    args = ["task=reacher-hard", "mask=none,critic", "seed=0,1", *TINY, "resume=auto"]
    args.append(f"hydra.sweep.dir={out}")
    proc = sweep(args, tmp_path, slurm_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "sacct error" not in proc.stderr  # accounting answers submitit's status polls
    summaries = sorted(out.rglob("summary.json"))
    assert len(summaries) == 4
    assert all(json.loads(p.read_text())["status"] == "completed" for p in summaries)
    assert all(OmegaConf.load(p.parent / "config.yaml").num_threads == 1 for p in summaries)  # cpus_per_task
    assert proc.stdout.strip().splitlines()[-2:] == [  # the sweep ends as a run does
        f"done: 4 jobs in {out} (4 completed, 0 failed, 0 diverged)",
        f"plot them: absmask-report {out}",
    ]
    report = run_script("report.py", [str(out)], tmp_path)
    assert report.returncode == 0, report.stderr[-3000:]
    for name in ("figure1_sac.png", "returns.csv", "report.md"):
        assert (out / "report" / name).exists(), name


def test_a_failing_job_does_not_stop_the_others(tmp_path, slurm_env):
    out = tmp_path / "sweep"
    proc = sweep(["task=reacher-hard", "seed=0,-1", *TINY, f"hydra.sweep.dir={out}"], tmp_path, slurm_env)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert f"done: 2 jobs in {out} (1 completed, 1 failed, 0 diverged)" in proc.stdout
    (summary,) = out.rglob("summary.json")
    assert json.loads(summary.read_text())["status"] == "completed"
    report = run_script("report.py", [str(out)], tmp_path)
    assert report.returncode == 0, report.stderr[-3000:]
    assert "no summary.json" in (out / "report" / "report.md").read_text()


LONGER = [  # reacher-hard's own 1000-step episodes: long enough for a requeue to land mid-run
    "algo=sac",
    "task=reacher-hard",
    "total_frames=3000",
    "algo.learning_starts=1500",
    "eval.interval=1000",
    "eval.episodes=2",
    "eval.max_steps=30",
    "algo.hidden_sizes=[16,16]",
    "algo.batch_size=16",
    "logger=csv",
    "log_interval=500",
    "seed=0",
]
RUN_DIR = "0_sac_reacher-hard_critic_seed0"


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """``LONGER`` run uninterrupted, outside Slurm."""
    job = tmp_path_factory.mktemp("reference") / "job"
    proc = run_script("run.py", [*LONGER, f"hydra.run.dir={job}"], job.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return job


def start_sweep(
    args: list[str], out: Path, slurm_env: dict[str, str], **launcher: object
) -> subprocess.Popen:
    overrides = [f"hydra.launcher.{k}={v}" for k, v in launcher.items()]
    return subprocess.Popen(
        [sys.executable, str(ROOT / "run.py"), "-m", *SLURM, *overrides, *args, "resume=auto"]
        + [f"hydra.sweep.dir={out}"],
        cwd=out.parent,
        env={**SCRIPT_ENV, **slurm_env},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def running_job(run_dir: Path, launcher: subprocess.Popen, slurm_env: dict[str, str]) -> str:
    """The id of the sweep's one job, once it has written its first checkpoint."""
    deadline = time.monotonic() + 300
    while not (run_dir / "job_state.pt").exists():
        assert time.monotonic() < deadline and launcher.poll() is None, "no checkpoint"
        time.sleep(0.5)
    squeue = subprocess.run(
        ["squeue", "-h", "-o", "%i"], env={**os.environ, **slurm_env}, capture_output=True, text=True
    )
    (job,) = squeue.stdout.split()
    return job


def test_a_requeued_job_continues_from_its_checkpoint_exactly(tmp_path, slurm_env, reference):
    """``scontrol requeue`` after the first checkpoint, as a preempting scheduler does: Slurm
    SIGTERMs the job mid-episode, it checkpoints, waits in the queue and runs again with the same
    overrides; ``resume=true`` continues the same episode, and its ``evaluations.csv`` equals an
    uninterrupted run's in every column but the wall time."""
    out = tmp_path / "sweep"
    launcher = start_sweep(LONGER, out, slurm_env)
    job = running_job(out / RUN_DIR, launcher, slurm_env)
    subprocess.run(["scontrol", "requeue", job], env={**os.environ, **slurm_env}, check=True, timeout=60)
    output, _ = launcher.communicate(timeout=900)
    assert launcher.returncode == 0, output[-3000:]
    log = (out / RUN_DIR / "run.log").read_text()
    assert "interrupted by SIGTERM" in log and "resumed" in log
    assert rows(out / RUN_DIR) == rows(reference)


# Long enough that the first attempt is still training when the time-limit signal comes (30 to 90 s
# after the start: Slurm sends it up to a minute early) on a fast machine too: 20000 frames took 73 s
# on one CI machine and 140 s on another, so 40000. A slow machine may be signalled twice; each
# attempt resumes (``max_num_timeout`` is 20).
TIME_LIMITED = [*LONGER, "total_frames=40000"]


def test_a_job_at_its_time_limit_is_requeued_by_submitit_and_resumes_exactly(tmp_path, slurm_env):
    """A 2-minute limit with submitit's signal 30 s ahead: SIGUSR2 reaches the training loop, which
    checkpoints at the next step and then hands the signal to submitit's handler, which requeues
    the job (its ``timed-out`` path); the next attempt resumes at that frame. The same run,
    uninterrupted and outside Slurm, runs meanwhile on the other core."""
    reference = subprocess.Popen(
        [sys.executable, str(ROOT / "run.py"), *TIME_LIMITED, f"hydra.run.dir={tmp_path / 'reference'}"],
        cwd=tmp_path,
        env=SCRIPT_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    out = tmp_path / "sweep"
    launcher = start_sweep(TIME_LIMITED, out, slurm_env, timeout_min=2, signal_delay_s=30)
    output, _ = launcher.communicate(timeout=1200)
    assert launcher.returncode == 0, output[-3000:]
    assert reference.wait(timeout=600) == 0
    log = (out / RUN_DIR / "run.log").read_text()
    assert "interrupted by SIGUSR2" in log and "resumed" in log
    errors = "".join(p.read_text() for p in out.glob(".submitit/*/*_log.err"))
    assert "Caught signal SIGUSR2" in errors and "this job is timed-out" in errors
    assert rows(out / RUN_DIR) == rows(tmp_path / "reference")


def test_a_cancelled_job_ends_the_sweep_and_resume_continues_it(tmp_path, slurm_env, reference):
    """``scancel``: the job checkpoints on Slurm's SIGTERM and is marked ``interrupted``; the
    launcher reads ``CANCELLED`` from accounting and exits 1 instead of waiting; the same sweep
    command again continues the job to the uninterrupted run's results."""
    out = tmp_path / "sweep"
    launcher = start_sweep(LONGER, out, slurm_env)
    job = running_job(out / RUN_DIR, launcher, slurm_env)
    subprocess.run(["scancel", job], env={**os.environ, **slurm_env}, check=True, timeout=60)
    output, _ = launcher.communicate(timeout=300)
    assert launcher.returncode == 1 and "CANCELLED" in output, output[-3000:]
    summary = json.loads((out / RUN_DIR / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "SIGTERM" in summary["error"]
    again = start_sweep(LONGER, out, slurm_env)
    output, _ = again.communicate(timeout=900)
    assert again.returncode == 0, output[-3000:]
    assert json.loads((out / RUN_DIR / "summary.json").read_text())["status"] == "completed"
    assert rows(out / RUN_DIR) == rows(reference)
