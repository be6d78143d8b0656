"""The breakdown map on real runs (fast tier: seconds): a tiny two-family, two-ratio set of -D
and -C SAC runs (one cell left out), their per-group gate means and input sensitivity in the
records, and ``report.py --map`` drawing every cell and marking the missing one."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from absmask_rl.envs.distractors.transform import DISTRACTOR_GROUPS, label_group
from absmask_rl.report.build import main as report_main
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

COMMON = [
    "task=cheetah-run",
    "algo=sac",
    "algo.hidden_sizes=[32,32]",
    "algo.batch_size=32",
    "total_frames=300",
    "algo.learning_starts=150",
    "eval.interval=150",
    "eval.episodes=2",
    "eval.max_steps=40",
    "logger=none",
    "batch_seeds=2",
]
FAMILIES = ("paper", "ou")
RATIOS = ((2, 3), (4, 1))
MISSING = ("ou", (4, 1), "critic")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("map")
    for family in FAMILIES:
        for c, u in RATIOS:
            for mask in ("none", "critic"):
                if (family, (c, u), mask) == MISSING:
                    continue
                overrides = [*COMMON, f"distractors={family}", f"mask={mask}"]
                overrides += [f"distractors.n_controllable={c}", f"distractors.n_uncontrollable={u}"]
                run_experiment(build_experiment(compose_config(overrides), root / f"{family}_{c}_{u}_{mask}"))
    return root


def test_the_per_group_gate_means_are_the_means_of_the_recorded_gates(sweep):
    run = sweep / "paper_2_3_critic" / "seed1"
    with open(run / "evaluations.csv") as f:
        rows = list(csv.DictReader(f))
    labels = [c.removeprefix("alpha/critic/") for c in rows[0] if c.startswith("alpha/critic/")]
    assert len(rows) == 2 and len(labels) == 17 + 5
    for row in rows:
        for group in ("relevant", "controllable", "uncontrollable", "distractor"):
            members = [
                float(row[f"alpha/critic/{label}"])
                for label in labels
                if label_group(label) == group
                or (group == "distractor" and label_group(label) in DISTRACTOR_GROUPS)
            ]
            assert float(row[f"alpha_mean/critic/{group}"]) == pytest.approx(
                sum(members) / len(members), rel=1e-6
            )
    summary = json.loads((run / "summary.json").read_text())
    last = rows[-1]
    for group, value in summary["alpha_group_mean"]["critic"].items():
        if value is not None:
            assert value == pytest.approx(float(last[f"alpha_mean/critic/{group}"]), rel=1e-6)


def test_every_run_records_the_input_sensitivity_of_its_policy_and_critics(sweep):
    for run in sorted(sweep.glob("*/seed*")):
        s = json.loads((run / "summary.json").read_text())["input_sensitivity"]
        assert set(s) == {"states", "policy", "critic_0", "critic_1", "per_input"}, run
        assert s["states"] > 0 and s["policy"]["relevant"] > 0
        assert len(s["per_input"]["policy"]) == 17 + sum(int(x) for x in run.parent.name.split("_")[1:3])


def test_report_map_draws_every_cell_and_marks_the_missing_one(sweep, tmp_path, capsys):
    out = tmp_path / "map"
    assert report_main([str(sweep), "--map", "--out", str(out)]) == 0
    assert "8 map entries (1 missing)" in capsys.readouterr().out
    with open(out / "map.csv") as f:
        rows = list(csv.DictReader(f))
    cells = {(r["family"], r["ratio"], r["variant"]): r for r in rows}
    assert set(cells) == {(f, f"{c}+{u}", v) for f in FAMILIES for c, u in RATIOS for v in ("D", "C")}
    missing = cells[("ou", "4+1", "C")]
    assert missing["status"] == "missing" and missing["seeds"] == "0" and missing["gate_auroc"] == ""
    for key, r in cells.items():
        if r["status"] == "missing":
            continue
        assert r["seeds"] == "2" and float(r["sensitivity_uncontrollable"]) > 0, key
        if key[2] == "C":
            assert 0 <= float(r["gate_auroc"]) <= 1 and r["gate_uncontrollable"] != ""
            assert r["return_vs_D"] != ""
        else:
            assert r["gate_auroc"] == "" and r["return_vs_D"] == ""
    text = (out / "map.md").read_text()
    assert "| ou | 4+1 | C | 0 | missing |" in text
    assert (out / "map_sac_cheetah-run_C.png").exists() and (out / "map_sac_cheetah-run_C.pdf").exists()


def test_report_map_without_runs_says_so(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert report_main([str(tmp_path / "empty"), "--map"]) == 2
    assert "no completed run" in capsys.readouterr().err


def test_report_map_refuses_runs_of_different_settings(sweep, tmp_path, capsys):
    """A run of another budget in a cell would be averaged with the others: refused, keys named."""
    other = tmp_path / "other"
    overrides = [*COMMON, "distractors=paper", "mask=critic", "algo.actor_lr=0.001"]
    overrides += ["distractors.n_controllable=2", "distractors.n_uncontrollable=3"]
    run_experiment(build_experiment(compose_config(overrides), other))
    assert report_main([str(sweep), str(other), "--map", "--out", str(tmp_path / "map")]) == 2
    err = capsys.readouterr().err
    assert "2 settings" in err and "algo.actor_lr" in err
    assert not (tmp_path / "map").exists()
