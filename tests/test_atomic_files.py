"""Run-directory files a failing write cannot leave empty or half-written.

The write is made to fail for real: a child process under ``RLIMIT_FSIZE`` (the kernel refuses
to grow a file past the limit, ``EFBIG``), which is how a write dies half-way on a full disk too.
A plain ``open(path, "w")`` truncates the file first and would leave it empty."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from absmask_rl.report.results import load
from absmask_rl.run import jobs
from absmask_rl.run.records import RunRecords
from tests.conftest import CONF, ROOT, compose_config
from tests.test_report import write_run

FAULTED_SUMMARY = """
import resource, signal, sys
import torch
from pathlib import Path
from omegaconf import OmegaConf
from absmask_rl.run.records import RunRecords
cfg = OmegaConf.create({"algo": {"name": "sac"}, "task": {"name": "reacher-hard"}, "mask": {"mode": "critic"},
    "distractors": {"n_controllable": 2, "n_uncontrollable": 2}, "seed": 0})
run_dir = Path(sys.argv[1])
n = int(sys.argv[2])
records = RunRecords(run_dir, [f"relevant:x[{i}]" for i in range(n)], ["critic"])
records.add_evaluation(100, torch.tensor([1.0]), {"critic": torch.full((n,), 0.5)})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a signal
limit = int(sys.argv[3])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
try:
    records.write_summary(cfg, 100, status="failed")
except OSError as e:
    print("refused:", e.errno)
"""


def write_summary_under_limit(run_dir: Path, n_labels: int, limit: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", FAULTED_SUMMARY, str(run_dir), str(n_labels), str(limit)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_a_summary_write_that_fails_half_way_leaves_the_previous_one(tmp_path: Path) -> None:
    old = json.dumps({"status": "completed", "frames": 50})
    (tmp_path / "summary.json").write_text(old)
    # the previous summary is smaller than the limit, the new one (3,000 labels) far larger
    result = write_summary_under_limit(tmp_path, 3000, 16_384)
    assert "refused: 27" in result.stdout, result.stderr[-2000:]  # EFBIG: the write did fail
    assert (tmp_path / "summary.json").read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluations.csv", "summary.json"]  # no temp left
    records = RunRecords(tmp_path, ["relevant:x[0]"], ["critic"])  # one that can be written replaces it
    records.add_evaluation(100, torch.tensor([1.0]), {"critic": torch.full((1,), 0.5)})
    records.write_summary(compose_config(["task=reacher-hard"]), 100, status="failed")
    records.close()
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "failed"


def test_write_bytes_replaces_the_file_whole_and_keeps_it_readable(tmp_path: Path) -> None:
    path = tmp_path / "meta.json"
    jobs.write_text(path, "one")
    jobs.write_bytes(path, b"two")
    assert path.read_text() == "two" and oct(path.stat().st_mode & 0o777) == "0o644"
    assert [p.name for p in tmp_path.iterdir()] == ["meta.json"]


def test_a_full_disk_is_recognised_through_torchs_wrapping() -> None:
    import errno

    try:
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError as inner:
            raise RuntimeError("[enforce fail at inline_container.cc:672] unexpected pos") from inner
    except RuntimeError as outer:
        assert jobs.as_disk_full(outer, Path("x")) is not None
    assert jobs.as_disk_full(OSError(errno.EACCES, "Permission denied"), Path("x")) is None


def test_the_report_lists_runs_with_an_empty_or_missing_summary_and_reports_the_others(
    tmp_path: Path,
) -> None:
    sweep = tmp_path / "sweep"
    for seed in range(3):
        write_run(sweep, f"ok{seed}", [1.0, 2.0], overrides=(f"seed={seed}",))
    empty = write_run(sweep, "empty", [1.0, 2.0], overrides=("seed=7",))
    (empty / "summary.json").write_text("")
    missing = write_run(sweep, "missing", [1.0, 2.0], overrides=("seed=8",))
    (missing / "summary.json").unlink()
    groups, _, excluded = load([sweep])
    assert sorted(r.path.name for g in groups for r in g.runs) == ["ok0", "ok1", "ok2"]
    reasons = {e.path.name: e.reason for e in excluded}
    assert set(reasons) == {"empty", "missing"}, reasons
    assert "unreadable" in reasons["empty"] and "no summary.json" in reasons["missing"]


def test_evaluate_skips_a_job_it_cannot_read_and_evaluates_the_others(tmp_path: Path, capsys) -> None:
    """Two jobs below one directory, one with a truncated ``job_state.pt`` (what a crash of an
    older version could leave): the other is evaluated, the bad one named, exit 2."""
    import shutil

    from absmask_rl.report import evaluate
    from absmask_rl.run.train import train
    from tests.conftest import compose_config
    from tests.test_checkpoint_compat import OVERRIDES

    good, bad = tmp_path / "sweep" / "good", tmp_path / "sweep" / "bad"
    train(compose_config([*OVERRIDES, "total_frames=400"]), good)
    shutil.copytree(good, bad)
    (bad / "seed0" / "summary.json").write_text("")  # not read: cannot stop the evaluation
    state = (bad / "job_state.pt").read_bytes()
    (bad / "job_state.pt").write_bytes(state[: len(state) // 2])
    assert evaluate.main([str(tmp_path / "sweep")]) == 2
    err = capsys.readouterr().err
    assert f"skipped {bad}" in err and "truncated or corrupt" in err and "1 of 2 jobs skipped" in err
    assert (good / "seed0" / "evaluate" / "evaluation.json").exists()
    assert not (bad / "seed0" / "evaluate").exists()


@pytest.mark.parametrize("key", ["replay_check=maybe", "replay_check=[1]"])
def test_replay_check_must_be_a_boolean(key: str) -> None:
    from absmask_rl.run.config import ConfigError, compose, validate

    with pytest.raises(ConfigError, match="replay_check=.* is invalid: must be true or false"):
        validate(compose(CONF, [key]))  # a wrong type while composing
