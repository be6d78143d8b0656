"""A job directory is data: the tools never run code from it, never follow a path out of it, and a
resume acts only on its own job. Each case below takes a copy of a tiny trained SAC seed batch,
does to it what a damaged copy or an attacker's could, and runs the real entry points on it: the
job resumes exactly (its evaluations equal an uninterrupted run's, bit for bit on this machine) or
the tool refuses in one ``error:`` line with exit 2, and no marker file (what a planted pickle
creates when it runs) nor any file outside the job ever appears.

The jobs: ``reference`` trains 900 frames; ``half`` the same config to 600 frames, which a resume
takes on to 900 (``algo.buffer_size=500``: the ring buffer has wrapped at the checkpoint).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from absmask_rl.run import checkpoint
from absmask_rl.run.train import train
from tests.conftest import ROOT, SCRIPT_ENV, compose_config, run_without_traceback
from tests.test_checkpoint_compat import OVERRIDES as COMPAT_OVERRIDES

pytestmark = pytest.mark.slow

OVERRIDES = [  # the schema-3 fixture's config, with a ring buffer that wraps and three evaluations
    *(o for o in COMPAT_OVERRIDES if not o.startswith("eval.interval=")),
    "algo.buffer_size=500",
    "eval.interval=300",
]


class Planted:
    """A pickle that, if anything ever unpickles it, creates ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture(scope="module")
def jobs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("jobs")
    train(compose_config([*OVERRIDES, "total_frames=900"]), root / "reference")
    train(compose_config([*OVERRIDES, "total_frames=600"]), root / "half")
    return {"reference": root / "reference", "half": root / "half"}


@pytest.fixture
def job(jobs: dict[str, Path], tmp_path: Path) -> Path:
    """A fresh copy of the 600-frame job, inside ``tmp_path/inside``."""
    copy = tmp_path / "inside" / "job"
    shutil.copytree(jobs["half"], copy)
    (tmp_path / "outside").mkdir()
    return copy


def rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "evaluations.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def tree(directory: Path) -> dict[str, str]:
    """Every file below ``directory`` and the SHA-256 of its bytes (links: where they point)."""
    out = {}
    for path in sorted(directory.rglob("*")):
        if path.is_symlink():
            out[str(path.relative_to(directory))] = f"-> {os.readlink(path)}"
        elif path.is_file():
            out[str(path.relative_to(directory))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def resume(job: Path, *extra: str) -> subprocess.CompletedProcess:
    return run_without_traceback(
        [*OVERRIDES, "total_frames=900", f"hydra.run.dir={job}", "resume=true", *extra], job.parent
    )


def one_error_line(result: subprocess.CompletedProcess, *needles: str) -> str:
    assert result.returncode == 2, result.stderr[-3000:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr[-3000:]
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


def assert_exact(job: Path, jobs: dict[str, Path]) -> None:
    for s in (0, 1):
        assert rows(job / f"seed{s}") == rows(jobs["reference"] / f"seed{s}")


def rewrite(path: Path, change) -> None:
    """Change a state file and give it a valid trailer again (a digest detects damage, not intent)."""
    state = checkpoint._load(path)
    change(state)
    path.write_bytes(checkpoint._serialized(state))


def job_files(files: dict[str, str]) -> dict[str, str]:
    """The job's own files: not what Hydra and the lock make for the command itself."""
    return {
        k: v for k, v in files.items() if k not in ("trainer.lock", "run.log") and not k.startswith(".hydra")
    }


def nothing_outside(tmp_path: Path, marker: Path | None = None) -> None:
    assert list((tmp_path / "outside").iterdir()) == []
    assert marker is None or not marker.exists()


def test_a_crafted_job_state_carrying_a_pickle_is_one_line_and_never_runs(job, tmp_path):
    marker = tmp_path / "outside" / "ran"
    state = checkpoint._load(job / "job_state.pt")
    state["evil"] = Planted(marker)
    (job / "job_state.pt").write_bytes(checkpoint._serialized(state))
    one_error_line(resume(job), "job_state.pt holds pickled objects")
    result = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), str(job)], capture_output=True, text=True, env=SCRIPT_ENV
    )
    assert result.returncode == 2 and "holds pickled objects" in result.stderr, result.stderr[-2000:]
    nothing_outside(tmp_path, marker)


def test_a_pickled_seed_checkpoint_is_one_line(job, tmp_path):
    marker = tmp_path / "outside" / "ran"
    rewrite(job / "seed1" / "checkpoint.pt", lambda s: s.update(evil=Planted(marker)))
    one_error_line(resume(job), "seed1/checkpoint.pt holds pickled objects")
    nothing_outside(tmp_path, marker)


def test_pickles_planted_in_every_replay_file_never_run_and_the_job_resumes_exactly(job, jobs, tmp_path):
    """TorchRL's ``loads`` unpickles ``replay/prefetch.pkl`` and reads ``meta.json`` with pickling
    allowed; the stack reads neither, nor any other file it did not write."""
    import pickle

    marker = tmp_path / "outside" / "ran"
    payload = pickle.dumps(Planted(marker))
    for name in ("prefetch.pkl", "transform.t", "buffer_metadata.json", "storage/storage_metadata.json"):
        (job / "replay" / name).write_bytes(payload)
    (job / "replay" / "storage" / "meta.json").write_bytes(payload)
    for s in (0, 1):
        (job / f"seed{s}" / "prefetch.pkl").write_bytes(payload)
    (job / "seed0" / "summary.json").write_bytes(payload)  # set aside as damaged
    (job / "seed1" / "evaluations.csv").write_bytes(payload)  # rebuilt from the checkpoint's copy
    result = resume(job)
    assert result.returncode == 0, result.stderr[-3000:]
    assert_exact(job, jobs)
    evaluated = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), str(job)], capture_output=True, text=True, env=SCRIPT_ENV
    )
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    reported = subprocess.run(
        [sys.executable, str(ROOT / "report.py"), str(job), "--out", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        env=SCRIPT_ENV,
    )
    assert reported.returncode == 0, reported.stderr[-2000:]
    nothing_outside(tmp_path, marker)


@pytest.mark.parametrize("name", ["../../../outside/x.memmap", "/tmp/absmask-outside.memmap", "observation"])
def test_a_replay_layout_naming_other_files_is_one_line(job, tmp_path, name):
    def change(state: dict) -> None:
        layout = state["replay"]["layout"]
        layout[name] = layout.pop("observation.memmap")

    rewrite(job / "job_state.pt", change)
    before = tree(job)
    one_error_line(resume(job), "replay", "cannot be loaded", "describes replay files")
    nothing_outside(tmp_path)
    assert not Path("/tmp/absmask-outside.memmap").exists()
    assert job_files(tree(job)) == job_files(before)


def test_a_dangling_partial_link_is_refused_and_never_written_through(job, tmp_path):
    target = tmp_path / "outside" / "landed.pt"
    (job / "seed1" / "checkpoint.pt.partial").symlink_to(target)
    one_error_line(resume(job), "seed1/checkpoint.pt.partial is a symbolic link")
    assert not target.exists()
    nothing_outside(tmp_path)


def test_a_linked_record_is_refused_before_anything_is_written(job, tmp_path):
    outside = tmp_path / "outside" / "evaluations.csv"
    shutil.move(job / "seed0" / "evaluations.csv", outside)
    (job / "seed0" / "evaluations.csv").symlink_to(outside)
    before = outside.read_bytes()
    one_error_line(resume(job), "seed0/evaluations.csv is a symbolic link")
    assert outside.read_bytes() == before
    subprocess.run(
        [sys.executable, str(ROOT / "report.py"), str(job), "--out", str(tmp_path / "report")],
        capture_output=True,
        env=SCRIPT_ENV,
    )
    report = (tmp_path / "report" / "report.md").read_text()
    assert "seed0/evaluations.csv is a symbolic link" in report  # seed 0 left out, not read through it


def test_swapped_seed_checkpoints_are_one_line(job, tmp_path):
    a, b = job / "seed0" / "checkpoint.pt", job / "seed1" / "checkpoint.pt"
    data = a.read_bytes()
    a.write_bytes(b.read_bytes())
    b.write_bytes(data)
    before = tree(job)
    one_error_line(resume(job), "seed0/checkpoint.pt is seed 1's checkpoint, not seed 0's")
    after = tree(job)
    assert after["seed0/evaluations.csv"] == before["seed0/evaluations.csv"]
    assert after["seed1/evaluations.csv"] == before["seed1/evaluations.csv"]


def test_a_foreign_checkpoint_is_one_line(job):
    rewrite(job / "seed1" / "checkpoint.pt", lambda s: s.update(job_id="0123456789abcdef"))
    one_error_line(resume(job), "seed1/checkpoint.pt belongs to another job")


def test_a_deleted_job_state_beside_committed_checkpoints_is_one_line_never_a_restart(job):
    (job / "job_state.pt").unlink()
    before = tree(job)
    one_error_line(resume(job), "job_state.pt is missing beside committed checkpoints")
    after = tree(job)
    kept = [k for k in before if k.startswith(("replay/", "seed0/", "seed1/"))]
    assert {k: after.get(k) for k in kept} == {k: before[k] for k in kept}


def test_a_fresh_run_into_a_job_refuses_and_touches_nothing_and_overwrite_starts_over(job):
    before = tree(job)
    result = run_without_traceback([*OVERRIDES, "total_frames=600", f"hydra.run.dir={job}"], job.parent)
    one_error_line(result, "holds a job already", "resume=true", "overwrite=true")
    assert tree(job) == before
    old_id = checkpoint._load(job / "job_state.pt")["job_id"]
    result = run_without_traceback(
        [*OVERRIDES, "total_frames=600", f"hydra.run.dir={job}", "overwrite=true"], job.parent
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert checkpoint._load(job / "job_state.pt")["job_id"] != old_id


def test_overwrite_in_another_layout_leaves_the_new_job_and_only_what_the_stack_did_not_write(job):
    """A seed batch trained over by one seed: the batch's ``seed<s>/`` and the earlier report go
    (``report.py`` would count the stale seeds as runs); a file of the user's stays."""
    (job / "notes.txt").write_text("mine")
    (job / "seed1" / "mine.txt").write_text("mine")
    (job / "report").mkdir()
    (job / "report" / "report.md").write_text("the earlier job's")
    single = [o for o in OVERRIDES if not o.startswith("batch_seeds=")]
    result = run_without_traceback(
        [*single, "total_frames=600", f"hydra.run.dir={job}", "overwrite=true"], job.parent
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert [p.parent for p in job.rglob("summary.json")] == [job]
    assert not (job / "seed0").exists() and [p.name for p in (job / "seed1").iterdir()] == ["mine.txt"]
    assert (job / "notes.txt").read_text() == "mine" and not (job / "report").exists()
    assert list((job.parent.parent / "outside").iterdir()) == []


def test_torn_and_duplicated_rows_are_dropped_and_the_resume_is_exact(job, jobs):
    with open(job / "seed0" / "evaluations.csv", "a") as f:
        f.write("15")
    lines = (job / "seed1" / "evaluations.csv").read_text().splitlines(keepends=True)
    with open(job / "seed1" / "evaluations.csv", "a") as f:
        f.write(lines[1])
    result = resume(job)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (result.stdout + result.stderr).count("dropped 1 line(s) after the checkpoint's") == 2
    assert_exact(job, jobs)


def test_a_budget_below_the_checkpoint_is_one_line(job):
    """An interrupted job at frame 600 resumed with total_frames=300 (a completed one: nothing to do)."""
    for s in (0, 1):
        path = job / f"seed{s}" / "summary.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "status": "interrupted"}))
    result = run_without_traceback(
        [*OVERRIDES, "total_frames=300", f"hydra.run.dir={job}", "resume=true"], job.parent
    )
    one_error_line(result, "total_frames=300 is below the checkpoint's frame 600")


def start_resume(job: Path) -> subprocess.Popen:
    """``run.py`` resuming ``job`` to 900 frames in the background, its log (both streams) piped."""
    args = [*OVERRIDES, "total_frames=900", f"hydra.run.dir={job}", "resume=true"]
    env = {k: v for k, v in SCRIPT_ENV.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.Popen(
        [sys.executable, str(ROOT / "run.py"), *args],
        cwd=job.parent,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _rows_rewritten(job: Path, committed: bytes) -> int:
    """How many rows of the (full, 500-row) ring differ from the checkpoint's (the file's mtime
    is no sign: a resume reserves the files' blocks again)."""
    now = (job / "replay" / "storage" / "observation.memmap").read_bytes()
    if len(now) != len(committed):
        return 0
    a, b = (np.frombuffer(x, dtype=np.uint8).reshape(500, -1) for x in (now, committed))
    return int((a != b).any(axis=1).sum())


def test_a_wrapped_buffer_killed_after_a_resume_resumes_exactly(job, jobs):
    """The checkpoint at 600 was the run's last (its summaries say completed at 600); a resume
    from it writes replay rows over the wrapped ring, then dies by SIGKILL before its next
    checkpoint. The next resume neither calls those rows corrupt (the checkpoint itself says a
    resumed run started from it) nor samples them: the checkpoint kept the rows ahead of its
    cursor, and puts them back."""
    committed = (job / "replay" / "storage" / "observation.memmap").read_bytes()
    proc = start_resume(job)
    try:
        for line in proc.stdout:  # synchronised on the run's own log line, then on the replay file
            if "resumed" in line and "at frame 600" in line:
                break
        deadline = time.monotonic() + 120
        # well into the 300 rows before its next checkpoint: a resume that sampled the killed
        # run's rows (not the checkpoint's) would then show in its evaluations
        while _rows_rewritten(job, committed) < 150 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)
        assert checkpoint._load(job / "job_state.pt")["frame"] == 600, "killed too late: after a checkpoint"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
        proc.stdout.close()
    assert _rows_rewritten(job, committed) >= 150, "killed before it wrote its rows"
    assert not checkpoint._load(job / "job_state.pt")["final"]
    result = resume(job)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "replay buffer differs" not in result.stderr
    assert_exact(job, jobs)


def test_evaluate_during_a_trainers_commits_changes_nothing_and_the_trainer_finishes_exactly(job, jobs):
    trainer = start_resume(job)
    evaluations = []
    while trainer.poll() is None:
        evaluations.append(
            subprocess.run(
                [sys.executable, str(ROOT / "evaluate.py"), str(job), "--episodes", "1"],
                capture_output=True,
                text=True,
                env=SCRIPT_ENV,
            )
        )
    log, _ = trainer.communicate()
    assert trainer.returncode == 0, log[-3000:]
    assert_exact(job, jobs)
    assert evaluations and all(e.returncode == 0 for e in evaluations), [e.stderr[-500:] for e in evaluations]


@pytest.mark.parametrize("name", ["seed0/evaluations.csv", "replay/storage/action.memmap"])
def test_an_unwritable_job_file_is_one_line(job, name):
    path = job / name
    if subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not supported on this file system")
    try:
        one_error_line(resume(job), name, "cannot be written")
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


def test_a_quoted_run_dir_means_one_directory_to_the_checks_and_the_resume(jobs, tmp_path):
    job = tmp_path / "a b" / "job"
    shutil.copytree(jobs["half"], job)
    result = run_without_traceback(
        [*OVERRIDES, "total_frames=900", f'hydra.run.dir="{job}"', "resume=true"], tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert_exact(job, jobs)


def test_a_pickle_as_a_config_is_one_line_and_never_runs(job, tmp_path):
    import pickle

    marker = tmp_path / "outside" / "ran"
    (job / "seed1" / "config.yaml").write_bytes(pickle.dumps(Planted(marker)))
    one_error_line(resume(job), "seed1/config.yaml is damaged")
    evaluated = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), str(job)], capture_output=True, text=True, env=SCRIPT_ENV
    )
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]  # it reads the first seed's config
    nothing_outside(tmp_path, marker)
