"""A job directory written by an older layout of the package still resumes and evaluates exactly.

``fixtures/sac_batch_v3`` is a 2-seed SAC job (reacher-hard, 2 + 2 distractors, 400 frames), run
directory schema 3, written before the run lifecycle moved into ``absmask_rl/run/`` and the
after-training tools into ``absmask_rl/analysis/``. ``sac_batch_v3_resumed600_seed<s>.csv`` are
the evaluations of that job resumed to 600 frames (``total_frames=600 resume=true``) with that
code (``wall_time_s`` dropped). Checkpoints are loaded with ``torch.load(weights_only=True)``, so
they can hold no project class; this checks that the moves kept everything else (config keys,
replay layout, the random streams' order) as it was.

Made with, from the repository root of that version::

    python run.py algo=sac task=reacher-hard batch_seeds=2 algo.hidden_sizes=[16,16] \\
        algo.learning_starts=200 algo.batch_size=16 eval.interval=200 eval.episodes=2 \\
        eval.max_steps=50 log_interval=100 logger=none distractors.n_controllable=2 \\
        distractors.n_uncontrollable=2 total_frames=400 hydra.run.dir=<dir>

(then ``total_frames=600 resume=true`` on a copy for the expected rows).
"""

from __future__ import annotations

import csv
import json
import math
import pickletools
import shutil
import zipfile
from pathlib import Path

import pytest

import evaluate
from absmask_rl.run.train import train
from tests.conftest import compose_config

FIXTURES = Path(__file__).parent / "fixtures"
JOB = FIXTURES / "sac_batch_v3"
OVERRIDES = [
    "algo=sac",
    "task=reacher-hard",
    "batch_seeds=2",
    "algo.hidden_sizes=[16,16]",
    "algo.learning_starts=200",
    "algo.batch_size=16",
    "eval.interval=200",
    "eval.episodes=2",
    "eval.max_steps=50",
    "log_interval=100",
    "logger=none",
    "distractors.n_controllable=2",
    "distractors.n_uncontrollable=2",
]


def rows_without_wall_time(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(f)]


def pickled_globals(path: Path) -> set[str]:
    """Every ``module name`` a torch checkpoint's pickle refers to."""
    with zipfile.ZipFile(path) as z:
        data = z.read(next(n for n in z.namelist() if n.endswith("data.pkl")))
    found, strings = set(), []
    for op, arg, _ in pickletools.genops(data):
        if op.name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE"):
            strings.append(arg)
        elif op.name == "GLOBAL":
            found.add(arg)
        elif op.name == "STACK_GLOBAL":
            found.add(" ".join(strings[-2:]))
    return found


@pytest.fixture
def old_job(tmp_path: Path) -> Path:
    job = tmp_path / "job"
    shutil.copytree(JOB, job)
    return job


def same_rows(got: list[dict[str, str]], expected: list[dict[str, str]]) -> bool:
    """Equal keys and values, a float to within float32 rounding of the CPU's kernels: the old code
    itself, resumed on an Intel AVX-512 CPU, differs from these rows (written on an AMD AVX2 one) by
    6e-8 on one value, and the current code equals the old code bit for bit on each. A resume that
    lost anything (the replay, a random stream's position, Adam's moments) differs by far more."""
    if [r.keys() for r in got] != [r.keys() for r in expected]:
        return False
    return all(
        a == b or math.isclose(float(a), float(b), rel_tol=1e-6, abs_tol=1e-7)
        for g, e in zip(got, expected, strict=True)
        for a, b in zip(g.values(), e.values(), strict=True)
    )


def test_old_job_resumes_exactly(old_job: Path) -> None:
    """Resumed to 600 frames, the old job's evaluations equal the old code's resumed ones (bit for
    bit on the CPU kind that wrote them; within float32 rounding on another)."""
    cfg = compose_config([*OVERRIDES, "total_frames=600", "resume=true"])
    summaries = train(cfg, old_job)
    assert [s["frames"] for s in summaries] == [600, 600]
    for s in (0, 1):
        got = rows_without_wall_time(old_job / f"seed{s}" / "evaluations.csv")
        assert [r["frame"] for r in got] == ["200", "400", "600"]
        assert same_rows(got, rows_without_wall_time(FIXTURES / f"sac_batch_v3_resumed600_seed{s}.csv"))
    for path in [old_job / "job_state.pt", *old_job.glob("seed*/checkpoint.pt")]:
        project = {g for g in pickled_globals(path) if g.startswith("absmask_rl")}
        assert not project, f"{path.name} pickles project paths a later move would break: {project}"


def test_old_job_evaluates_exactly_and_probes(old_job: Path, capsys: pytest.CaptureFixture) -> None:
    """``evaluate.py`` rebuilds the old job and reproduces its latest ``evaluations.csv`` row; its
    probe runs every condition on it."""
    assert evaluate.main([str(old_job)]) == 0
    assert "= evaluations.csv" in capsys.readouterr().out
    for s in (0, 1):
        report = json.loads((old_job / f"seed{s}" / "evaluate" / "evaluation.json").read_text())
        assert report["checkpoint_frame"] == 400
        assert report["matches_evaluations_csv"] is True, report
    assert evaluate.main([str(old_job), "--probe", "--factors", "2"]) == 0
    report = json.loads((old_job / "seed1" / "evaluate" / "evaluation.json").read_text())
    assert set(report["conditions"]) == {"own", "train", "fresh", "shift_x2", "constant"}
    assert report["sensitivity"] is not None
