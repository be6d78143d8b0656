"""``resume`` finds its job or refuses in one line: ``resume=<job dir>``, ``resume=true`` with no
directory or one that holds no job, and the latest interrupted job named in the refusal."""

from __future__ import annotations

import json
import os

import pytest

from absmask_rl.run.jobs import (
    exists_error,
    expand_resume,
    hold,
    holds_job,
    is_held,
    latest_interrupted,
    resume_error,
    saved_overrides,
    unwritable_error,
)
from tests.conftest import run_without_traceback


def job(path, statuses, checkpoint=True):
    """A job directory as a trainer leaves it: each seed's config.yaml and summary (``None``:
    none), and the job's checkpoint."""
    path.mkdir(parents=True)
    seeds = [path] if len(statuses) == 1 else [path / f"seed{k}" for k in range(len(statuses))]
    for seed, status in zip(seeds, statuses, strict=True):
        seed.mkdir(exist_ok=True)
        (seed / "config.yaml").write_text("seed: 0\n")
        if status is not None:
            (seed / "summary.json").write_text(json.dumps({"status": status}))
    if checkpoint:
        (path / "job_state.pt").write_bytes(b"x")
    return path


def test_resume_with_a_path_is_the_short_form_of_run_dir_and_resume_true():
    assert expand_resume(["task=walker-walk", "resume=outputs/a"]) == [
        "task=walker-walk",
        "hydra.run.dir=outputs/a",
        "resume=true",
    ]
    assert expand_resume(["-m", "resume=sweep"])[-2:] == ["hydra.sweep.dir=sweep", "resume=true"]
    assert expand_resume(["resume=true", "hydra.run.dir=x"]) == ["resume=true", "hydra.run.dir=x"]


def test_the_latest_interrupted_job_is_found_and_completed_ones_are_not(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert latest_interrupted() is None
    old = job(tmp_path / "outputs" / "a", ["interrupted"])
    done = job(tmp_path / "outputs" / "b", ["completed", "completed"])
    killed = job(tmp_path / "outputs" / "c" / "d", ["completed", None])  # a SIGKILL: one summary missing
    os.utime(old / "job_state.pt", (1, 1))
    os.utime(done / "job_state.pt", (10**10, 10**10))
    assert latest_interrupted().resolve() == killed.resolve()
    assert holds_job(old) and not holds_job(tmp_path / "outputs")
    with hold(killed):  # a trainer runs it now: not a job to resume, the one before is named
        assert is_held(killed) and latest_interrupted().resolve() == old.resolve()
    assert not is_held(killed) and latest_interrupted().resolve() == killed.resolve()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["resume=true"], "resume=true needs the job's directory: resume=<job dir>"),
        (["resume=true", "hydra.run.dir=nowhere"], "hydra.run.dir=nowhere does not exist"),
        (["resume=true", "hydra.run.dir=outputs"], "holds no job"),
        (["-m", "resume=true", "hydra.sweep.dir=nowhere"], "there is no sweep to resume"),
    ],
)
def test_resume_pointing_at_no_job_is_one_line_naming_the_latest_interrupted_job(
    tmp_path, monkeypatch, argv, message
):
    monkeypatch.chdir(tmp_path)
    interrupted = job(tmp_path / "outputs" / "run", ["interrupted"])
    (interrupted / ".hydra").mkdir()  # what Hydra saved of its launch: the command names them
    (interrupted / ".hydra" / "overrides.yaml").write_text("- task=walker-walk\n- algo.gamma=0.9\n")
    error = resume_error(argv)
    assert message in error and "\n" not in error
    where = interrupted.relative_to(tmp_path)
    assert f"(absmask-run task=walker-walk algo.gamma=0.9 hydra.run.dir={where} resume=true)" in error
    assert resume_error(["resume=true", f"hydra.run.dir={interrupted}"]) is None
    assert resume_error(["resume=false"]) is None


@pytest.mark.slow
def test_run_py_resume_true_in_a_fresh_directory_exits_2_and_leaves_nothing(tmp_path):
    proc = run_without_traceback(["resume=true"], tmp_path, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "resume=true needs the job's directory" in proc.stderr
    assert list(tmp_path.iterdir()) == []  # no outputs/, no run directory


def test_a_fresh_sweep_into_a_sweep_that_holds_jobs_is_one_line(tmp_path):
    sweep = tmp_path / "sweep"
    argv = ["-m", "mask=none,critic", f"hydra.sweep.dir={sweep}"]
    assert exists_error(argv) is None  # not made yet
    (sweep / ".hydra").mkdir(parents=True)
    assert exists_error(argv) is None  # Hydra's own folder of the sweep: no job
    job(sweep / "0_sac", ["completed"])
    job(sweep / "1_sac", ["interrupted", None])
    assert exists_error(argv) == (
        f"{sweep} holds the jobs of a sweep already (2): resume=true continues them, another "
        "hydra.sweep.dir starts anew, overwrite=true trains over them"
    )
    for allowed in ("resume=true", "resume=auto", "overwrite=true"):
        assert exists_error([*argv, allowed]) is None, allowed


def test_the_saved_overrides_are_read_as_data_never_through_a_link(tmp_path):
    saved = tmp_path / "job" / ".hydra"
    saved.mkdir(parents=True)
    assert saved_overrides(saved.parent) == []  # none saved: the command has no overrides
    (saved / "overrides.yaml").write_text("- mask=none\n- 'seed=3'\n")
    assert saved_overrides(saved.parent) == ["mask=none", "seed=3"]
    for text in ("{a: 1}\n", "- [1, 2]\n", "- !!python/object:os.system x\n", "[unclosed\n"):
        (saved / "overrides.yaml").write_text(text)
        assert saved_overrides(saved.parent) == [], text
    outside = tmp_path / "outside.yaml"
    outside.write_text("- mask=none\n")
    (saved / "overrides.yaml").unlink()
    (saved / "overrides.yaml").symlink_to(outside)
    assert saved_overrides(saved.parent) == []


def test_a_run_directory_that_cannot_be_written_is_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    assert "is a file" in unwritable_error([f"hydra.run.dir={tmp_path / 'file' / 'run'}"])
    assert "/proc is not writable" in unwritable_error(["hydra.run.dir=/proc/absmask/run"])
    assert unwritable_error([f"hydra.run.dir={tmp_path / 'new' / 'run'}"]) is None
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["file"]
