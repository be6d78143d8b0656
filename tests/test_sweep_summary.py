"""A ``-m`` sweep ends as a run does: ``done: N jobs in <dir> (k completed, f failed, d
diverged)`` and the command that plots them, for the basic and joblib launchers (Slurm's
submitit: ``tests/test_slurm.py``), however its jobs ended."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from absmask_rl.run.cli import job_outcome, sweep_lines
from absmask_rl.run.jobs import resume_command
from tests.conftest import TINY, run_script


def job(sweep: Path, name: str, *statuses: str | None) -> Path:
    """A job directory as Hydra and the run leave it: ``.hydra``, then each seed's config and
    summary (``None``: no summary written; ``"torn"``: cut short; ``"link"``: a link to one)."""
    d = sweep / name
    (d / ".hydra").mkdir(parents=True)
    for k, status in enumerate(statuses):
        seed = d if len(statuses) == 1 else d / f"seed{k}"
        seed.mkdir(exist_ok=True)
        (seed / "config.yaml").write_text("seed: 0\n")
        if status == "link":
            (sweep.parent / "elsewhere.json").write_text(json.dumps({"status": "completed"}))
            (seed / "summary.json").symlink_to(sweep.parent / "elsewhere.json")
        elif status == "torn":
            (seed / "summary.json").write_text('{"status": "compl')
        elif status is not None:
            (seed / "summary.json").write_text(json.dumps({"status": status}))
    return d


def test_a_job_is_as_good_as_its_worst_seed(tmp_path):
    cases = {
        ("completed",): "completed",
        ("completed", "completed"): "completed",
        ("completed", "diverged"): "diverged",
        ("diverged", "failed"): "failed",
        ("completed", "interrupted"): "interrupted",
        ("completed", "torn"): "failed",
        ("completed", "link"): "failed",  # never followed out of the job
        (None,): "failed",  # a job that failed before it wrote a summary
    }
    for i, (statuses, outcome) in enumerate(cases.items()):
        assert job_outcome(job(tmp_path, str(i), *statuses)) == outcome, statuses


def test_the_closing_lines_count_the_jobs_by_outcome(tmp_path, monkeypatch):
    monkeypatch.delenv("PYTHONPATH", raising=False)
    sweep = tmp_path / "multirun" / "05-00-00"
    for i, statuses in enumerate([("completed",), ("completed",), ("diverged",), (None,)]):
        job(sweep, f"{i}_sac", *statuses)
    (sweep / ".hydra").mkdir()  # Hydra's own files of the sweep: not a job
    assert sweep_lines(sweep) == [
        f"done: 4 jobs in {sweep} (2 completed, 1 failed, 1 diverged)",
        f"plot them: absmask-report {sweep}",
    ]
    job(sweep, "4_sac", "interrupted")
    assert sweep_lines(sweep)[0].endswith("(2 completed, 1 failed, 1 diverged, 1 interrupted)")


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_a_sweep_with_a_failing_job_ends_with_its_summary(tmp_path, launcher):
    out = tmp_path / "sweep"
    args = ["-m", f"hydra/launcher={launcher}", "task=cartpole-balance", *TINY, "seed=0,-1"]
    proc = run_script("run.py", [*args, f"hydra.sweep.dir={out}"], tmp_path)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-2:] == [
        f"done: 2 jobs in {out} (1 completed, 1 failed, 0 diverged)",
        f"plot them: absmask-report {out}",
    ]
    if launcher != "basic":
        return
    again = run_script("run.py", [*args, f"hydra.sweep.dir={out}"], tmp_path)  # the same, by mistake
    assert again.returncode == 2 and again.stderr.strip() == (
        f"error: {out} holds the jobs of a sweep already (1): resume=true continues them, another "
        "hydra.sweep.dir starts anew, overwrite=true trains over them"
    )
    # A resume that every job refuses (another gamma) touches nothing, and its jobs count as failed,
    # not as the completed jobs their directories still hold.
    other = run_script("run.py", [*args, f"hydra.sweep.dir={out}", "resume=true", "algo.gamma=0.5"], tmp_path)
    assert other.returncode == 1 and "the config differs" in other.stderr, other.stderr[-3000:]
    assert (
        other.stdout.strip().splitlines()[-2] == f"done: 2 jobs in {out} (0 completed, 2 failed, 0 diverged)"
    )


def test_jobs_known_to_have_failed_in_this_launch_count_as_failed(tmp_path, monkeypatch):
    sweep = tmp_path / "sweep"
    refused = job(sweep, "0_sac", "completed")  # a resume refused it: its earlier summary stays
    job(sweep, "1_sac", "completed")
    assert sweep_lines(sweep, [refused])[0].endswith("(1 completed, 1 failed, 0 diverged)")


def test_a_printed_command_carries_the_pythonpath_it_was_run_with(tmp_path, monkeypatch):
    """Run from an example's directory with ``PYTHONPATH=.``: pasted there, the report command
    imports the run's plugin as the run did."""
    monkeypatch.setenv("PYTHONPATH", ".")
    assert (
        sweep_lines(tmp_path / "my sweep")[1]
        == f"plot them: PYTHONPATH=. absmask-report '{tmp_path / 'my sweep'}'"
    )
    assert resume_command(["mask=l1_gate"], Path("job")) == (
        "PYTHONPATH=. absmask-run mask=l1_gate hydra.run.dir=job resume=true"
    )
