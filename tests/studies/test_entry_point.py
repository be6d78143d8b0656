"""``study.py`` and its Hydra config: composition, validation, outputs of tiny end-to-end runs."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import pytest
from omegaconf import DictConfig

from absmask_rl.studies import run_study, validate
from absmask_rl.studies.common import StudyConfigError
from tests.conftest import compose_from, run_script

ROOT = Path(__file__).resolve().parents[2]
TINY_A = ["study=linear_regression", "study.steps=50", "study.n_seeds=3", "study.eval_points=100"]
TINY_B = ["study=toy_mdp", "study.n_seeds=2", "study.episodes=8", "study.batch_size=8", "study.n_states=6"]


def _compose(overrides: list[str]) -> DictConfig:
    return compose_from(ROOT / "absmask_rl" / "studies" / "conf", overrides)


def test_default_config_selects_linear_regression_with_the_paper_budget() -> None:
    cfg = _compose([])
    assert cfg.study.name == "linear_regression" and cfg.study["update"] == "expected"
    assert (cfg.study.steps, cfg.study.n_seeds, cfg.study.step_size) == (20000, 50, 0.01)
    b = _compose(["study=toy_mdp"]).study
    assert (b.n_seeds, b.episodes, b.gamma, b.reference_protocol) == (20, 2000, 0.9, False)
    validate(cfg)
    validate(_compose(["study=toy_mdp"]))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["study.update=exact"],
            r"study.update='exact' is invalid; allowed values: \['expected', 'sampled'\]",
        ),
        (["study.steps=0"], r"study.steps=0 is invalid; allowed values: integers > 0"),
        (["study.temperature=0"], r"study.temperature=0 is invalid; allowed values: numbers > 0"),
        (["study=toy_mdp", "study.variants=[oracle,gated]"], r"study.variants contains 'gated'"),
        (["study=toy_mdp", "study.temperature=-1"], r"study.temperature=-1 is invalid"),
        (["study=toy_mdp", "study.n_seeds=0"], r"study.n_seeds=0 is invalid"),
        (["study=toy_mdp", "study.episodes=-5"], r"study.episodes=-5 is invalid"),
        (["study=toy_mdp", "study.gamma=1.0"], r"study.gamma=1.0 is invalid"),
        (["study=toy_mdp", "study.reference_protocol=maybe"], r"study.reference_protocol='maybe' is invalid"),
        (["num_threads=0"], r"num_threads=0 is invalid"),
    ],
)
def test_bad_values_fail_before_any_work(overrides: list[str], message: str, tmp_path: Path) -> None:
    with pytest.raises(StudyConfigError, match=message):
        run_study(_compose(overrides), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return run_script("study.py", args, cwd, timeout=300)


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["study.update=exact"], "study.update='exact' is invalid; allowed values: ['expected', 'sampled']"),
        (
            ["study=toy_mdpp"],
            "study=toy_mdpp is not a preset (did you mean toy_mdp?); allowed: linear_regression, toy_mdp",
        ),
        (
            ["study.stepss=3"],
            "study.stepss is not a config key of study=linear_regression (did you mean study.steps or "
            "study.step_size or study.n_seeds?); allowed: study.name, study.update, study.slope, "
            "study.intercept, study.step_size, study.steps, study.n_seeds, study.batch_size, "
            "study.eval_points, study.temperature, study.thresholds",
        ),
        (["-m", "study.temperature=1,0"], "study.temperature=0 is invalid; allowed values: numbers > 0"),
    ],
)
def test_a_bad_command_line_is_one_line_leaving_nothing(args: list[str], line: str, tmp_path: Path) -> None:
    """The real entry point, as a user types it: exit 2, one line, no traceback, and nothing on
    disk (neither the run's directory nor Hydra's ``study.log``), as docs/studies.md promises."""
    run_dir = tmp_path / "x"
    result = _run([*args, f"hydra.run.dir={run_dir}", f"hydra.sweep.dir={run_dir}"], tmp_path)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == f"error: {line}", result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert not run_dir.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_study_a_command_writes_config_curves_figure_and_summary(tmp_path: Path) -> None:
    result = _run([*TINY_A, f"hydra.run.dir={tmp_path}"], ROOT)
    assert result.returncode == 0, result.stderr
    for name in ("config.yaml", "curves.csv", "loss.png", "summary.json"):
        assert (tmp_path / name).is_file(), name
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["schema_version"] == 1 and summary["study"] == "linear_regression"
    assert set(summary["steps_to_threshold"]) == {"oracle", "full", "gated"}
    assert set(summary["steps_to_threshold"]["oracle"]) == {"0.01", "0.0001"}
    assert len(summary["final_gates"]["mean"]) == 2
    with (tmp_path / "curves.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 51 and float(rows[0]["gated_gate_d_mean"]) == 0.5
    assert float(rows[-1]["oracle_mean"]) < float(rows[0]["oracle_mean"])


@pytest.mark.slow
def test_study_b_multirun_over_temperatures(tmp_path: Path) -> None:
    result = _run(["-m", *TINY_B, "study.temperature=1,10", f"hydra.sweep.dir={tmp_path}"], ROOT)
    assert result.returncode == 0, result.stderr
    summaries = sorted(tmp_path.rglob("summary.json"))
    assert len(summaries) == 2
    temperatures = set()
    for path in summaries:
        run_dir = path.parent
        for name in (
            "config.yaml",
            "q_errors.csv",
            "q_errors_per_seed.csv",
            "ground_truth.csv",
            "training.csv",
            "gates.csv",
            "q_error.png",
        ):
            assert (run_dir / name).is_file(), name
        summary = json.loads(path.read_text())
        temperatures.add(summary["temperature"])
        assert summary["schema_version"] == 1 and summary["gamma_dqn"] == summary["gamma_ground_truth"] == 0.9
        assert set(summary["mean_squared_error"]) == {"oracle", "full", "mask"}
        counts = summary["mask_vs_full"]
        assert counts["cells"] == 12
        assert counts["mask_better"] + counts["mask_worse"] + counts["not_significant"] == 12
        with (run_dir / "q_errors.csv").open() as f:
            assert len(list(csv.DictReader(f))) == 12
    assert temperatures == {1.0, 10.0}


def test_reference_protocol_switches_all_three_choices(tmp_path: Path) -> None:
    cfg = _compose([*TINY_B, "study.variants=[full]", "study.reference_protocol=true"])
    summary = run_study(cfg, tmp_path)
    assert summary["gamma_dqn"] == 0.99 and summary["gamma_ground_truth"] == 0.9
    assert summary["time_limit"] == "terminal" and summary["evaluation_distractors"] == "fresh constants"
    assert summary["mask_vs_full"] is None
