"""Sweeps on a real local Ray cluster (``ray start --head``) through Hydra's Ray launcher and
``hydra/launcher=ray_cluster``: a sweep whose jobs run as Ray tasks with one torch thread each,
complete, equal the same job run in one local process and report; a failing job that does not
stop the others.

Marked ``ray`` and run in an environment with the ``ray`` extra (``pip install -e ".[ray,test]"``;
``.ci/run`` makes one): ``python -m pytest -m ray``. The fixture starts a head node with 2 CPUs,
its own token and temp dir, and stops it with ``ray stop``, which stops every Ray process of this
user on the machine.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from tests.conftest import TINY, run_script
from tests.test_resume import rows

pytestmark = [pytest.mark.ray, pytest.mark.slow]  # real clusters: never in the fast tier

RAY = ["hydra/launcher=ray_cluster"]


@pytest.fixture(scope="module")
def ray_env() -> dict[str, str]:
    ray = shutil.which("ray", path=str(Path(sys.executable).parent))
    assert ray is not None, 'the Ray tests need the ray extra: pip install -e ".[ray,test]"'
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # Ray's socket paths must stay short
    env = {"RAY_AUTH_TOKEN": secrets.token_hex(32)}
    start = [ray, "start", "--head", "--port=0", "--num-cpus=2", f"--temp-dir={temp}"]
    start += ["--include-dashboard=false", "--disable-usage-stats"]
    up = subprocess.run(start, env={**os.environ, **env}, capture_output=True, text=True, timeout=180)
    assert up.returncode == 0, up.stdout[-3000:] + up.stderr[-3000:]
    yield env
    subprocess.run([ray, "stop", "--force"], capture_output=True, timeout=120)
    shutil.rmtree(temp, ignore_errors=True)


def sweep(args: list[str], cwd: Path, ray_env: dict[str, str]) -> subprocess.CompletedProcess:
    return run_script("run.py", ["-m", *RAY, *args], cwd, timeout=900, env=ray_env)


def test_a_sweep_runs_as_ray_tasks_completes_and_reports(tmp_path, ray_env):
    out = tmp_path / "sweep"
    args = ["task=reacher-hard", "mask=none,critic", "seed=0,1", *TINY, "resume=auto"]
    proc = sweep([*args, f"hydra.sweep.dir={out}"], tmp_path, ray_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Ray Launcher is launching 4 jobs" in proc.stdout + proc.stderr
    assert f"done: 4 jobs in {out} (4 completed, 0 failed, 0 diverged)" in proc.stdout
    summaries = sorted(out.rglob("summary.json"))
    assert len(summaries) == 4
    assert all(json.loads(p.read_text())["status"] == "completed" for p in summaries)
    assert all(OmegaConf.load(p.parent / "config.yaml").num_threads == 1 for p in summaries)
    local = run_script(
        "run.py",
        ["task=reacher-hard", "mask=critic", "seed=1", *TINY, f"hydra.run.dir={tmp_path / 'local'}"],
        tmp_path,
    )
    assert local.returncode == 0, local.stderr[-3000:]
    assert rows(out / "3_sac_reacher-hard_critic_seed1") == rows(tmp_path / "local")
    report = run_script("report.py", [str(out)], tmp_path)
    assert report.returncode == 0, report.stderr[-3000:]
    for name in ("figure1_sac.png", "returns.csv", "report.md"):
        assert (out / "report" / name).exists(), name


def test_a_failing_job_does_not_stop_the_others(tmp_path, ray_env):
    out = tmp_path / "sweep"
    proc = sweep(["task=reacher-hard", "seed=0,-1", *TINY, f"hydra.sweep.dir={out}"], tmp_path, ray_env)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert f"done: 2 jobs in {out} (1 completed, 1 failed, 0 diverged)" in proc.stdout
    (summary,) = out.rglob("summary.json")
    assert json.loads(summary.read_text())["status"] == "completed"
