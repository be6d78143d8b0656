"""Fault injection: a job damaged as a cluster (or an attacker) would damage it, then ``resume=true``.

One real SAC seed batch is killed (SIGKILL) after its frame-250 checkpoint; each case copies that
job directory, damages it, and resumes it with ``run.py``. Each case ends in one of two ways: a
resumed run whose ``evaluations.csv`` equals the uninterrupted run's (every column but the wall
time), or one line on stderr naming the file, exit 2, no traceback, and nothing of the job lost.
"""

from __future__ import annotations

import json
import shutil
import signal
from pathlib import Path

import pytest
import torch

from tests.conftest import run_without_traceback
from tests.test_resume import (
    CASES,
    reference_and_killed,
    rows,
    seed_dirs,
    start,
    wait_for_checkpoint,
    wait_for_line,
    wait_for_logged_frame,
)

ARGS = [*CASES["sac"], "batch_seeds=2"]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def jobs(tmp_path_factory) -> tuple[Path, Path]:
    """(the uninterrupted job, a job killed right after its frame-250 checkpoint)."""
    return reference_and_killed(ARGS, tmp_path_factory.mktemp("faults"), 250)


def copy_of(jobs, tmp_path: Path) -> Path:
    job = tmp_path / "job"
    shutil.copytree(jobs[1], job)
    return job


def resume(job: Path, *extra: str):
    return run_without_traceback([*ARGS, *extra, "resume=true", f"hydra.run.dir={job}"], job.parent)


def assert_equals_uninterrupted(jobs, job: Path, proc) -> None:
    assert proc.returncode == 0, proc.stderr[-3000:]
    for a, b in zip(seed_dirs(jobs[0]), seed_dirs(job), strict=True):
        assert rows(a) == rows(b)
        assert json.loads((b / "summary.json").read_text())["status"] == "completed"


def assert_refused(proc, *words: str) -> None:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    assert lines[-1].startswith("error: ") and all(w in lines[-1] for w in words), lines[-1]


def flip(path: Path, at: float) -> None:
    data = bytearray(path.read_bytes())
    i = int(len(data) * at) if at >= 0 else len(data) + int(at)
    data[i : i + 8] = bytes(b ^ 0xFF for b in data[i : i + 8])
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("name", ["seed0/checkpoint.pt", "job_state.pt"])
@pytest.mark.parametrize("at", [0.25, 0.5, -20])  # -20: inside the checksum itself
def test_a_flipped_byte_in_a_state_file_is_named_corrupt(jobs, tmp_path, name, at):
    job = copy_of(jobs, tmp_path)
    flip(job / name, at)
    before = (job / "seed0" / "evaluations.csv").read_bytes()
    assert_refused(resume(job), str(job / name), "corrupt")
    assert (job / "seed0" / "evaluations.csv").read_bytes() == before  # nothing rewritten


@pytest.mark.parametrize("partial", ["half", "empty", "junk"])
def test_an_uncommitted_partial_is_removed_and_the_job_resumes_exactly(jobs, tmp_path, partial):
    job = copy_of(jobs, tmp_path)
    data = (job / "seed1" / "checkpoint.pt").read_bytes()
    content = {"half": data[: len(data) // 2], "empty": b"", "junk": b"not a checkpoint"}[partial]
    (job / "seed1" / "checkpoint.pt.partial").write_bytes(content)  # a kill while it was written
    (job / "job_state.pt.partial").write_bytes(content)
    proc = resume(job)
    assert_equals_uninterrupted(jobs, job, proc)
    assert not list(job.rglob("*.partial"))


@pytest.mark.parametrize("damage", ["deleted", "cut mid-line", "header cut", "altered"])
def test_a_damaged_evaluations_csv_is_rebuilt_from_the_checkpoint(jobs, tmp_path, damage):
    job = copy_of(jobs, tmp_path)
    path = job / "seed1" / "evaluations.csv"
    text = path.read_text()
    if damage == "deleted":
        path.unlink()
    elif damage == "cut mid-line":
        path.write_text(text[: len(text) - 7])
    elif damage == "header cut":
        path.write_text(text[:10])
    else:
        path.write_text(text.replace(",", ";", 3))
    proc = resume(job)
    said = proc.stdout + proc.stderr  # the log's console lines
    assert f"{path} was" in said and "rebuilt from the checkpoint" in said
    assert_equals_uninterrupted(jobs, job, proc)


@pytest.mark.parametrize("content", ["{not json", "[]"])
def test_a_damaged_summary_is_set_aside_and_the_job_resumes_exactly(jobs, tmp_path, content):
    job = copy_of(jobs, tmp_path)
    (job / "seed0").joinpath("summary.json").write_text(content)
    proc = resume(job)
    said = proc.stdout + proc.stderr
    assert "summary.json" in said and "without it" in said
    assert_equals_uninterrupted(jobs, job, proc)


def test_a_removed_replay_buffer_is_one_line(jobs, tmp_path):
    job = copy_of(jobs, tmp_path)
    shutil.rmtree(job / "replay")
    assert_refused(resume(job), "replay")


def test_a_damaged_config_yaml_is_one_line(jobs, tmp_path):
    job = copy_of(jobs, tmp_path)
    (job / "seed0" / "config.yaml").write_text("algo: [unclosed\n")
    assert_refused(resume(job), str(job / "seed0" / "config.yaml"), "damaged")


def test_a_hand_edited_config_yaml_cannot_change_the_resumed_run(jobs, tmp_path):
    job = copy_of(jobs, tmp_path)
    for seed in (0, 1):
        path = job / f"seed{seed}" / "config.yaml"
        path.write_text(path.read_text().replace("gamma: 0.99", "gamma: 0.5"))
    assert_refused(resume(job, "algo.gamma=0.5"), "algo.gamma: 0.99 -> 0.5", "trained with")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_two_signals_during_the_checkpoint_write_still_commit_it(jobs, tmp_path, signum):
    """A signal, then a second once the run says it is committing the first one's checkpoint (a
    user's second Ctrl-C, Slurm's scancel): the second waits for the commit (a second SIGINT
    would otherwise stop the run in the middle of it); the job resumes exactly. Synchronised on
    the run's own log lines and files, not on time."""
    job = tmp_path / "job"
    proc = start([*ARGS, f"hydra.run.dir={job}"], tmp_path, tmp_path / "run.log")
    wait_for_checkpoint(job, 250, proc)
    wait_for_logged_frame(job / "seed0", 375, proc)  # some way after it: the signal's checkpoint is new
    proc.send_signal(signum)
    wait_for_line(job / "run.log", "committing the checkpoint", proc)
    proc.send_signal(signum)
    assert proc.wait(timeout=120) == 128 + signum, (tmp_path / "run.log").read_text()[-2000:]
    name = signal.Signals(signum).name
    assert f"interrupted by {name}" in (job / "run.log").read_text()  # Hydra's job log
    frame = torch.load(job / "job_state.pt", weights_only=True)["frame"]
    for d in seed_dirs(job):
        summary = json.loads((d / "summary.json").read_text())
        assert summary["status"] == "interrupted" and summary["frames"] == frame
    assert_equals_uninterrupted(jobs, job, resume(job))


def test_damaged_logger_rows_are_dropped_and_the_job_resumes_exactly(jobs, tmp_path):
    job = copy_of(jobs, tmp_path)
    path = next((job / "seed0" / "logs" / "scalars").rglob("*.csv"))
    text = path.read_text()
    path.write_text("garbage line\n" + text[: len(text) - 3])  # junk, and the last row cut
    proc = resume(job)
    assert "damaged rows dropped" in proc.stdout + proc.stderr
    assert_equals_uninterrupted(jobs, job, proc)
    assert all(line.count(",") == 1 for line in path.read_text().splitlines())
