"""Every distractor family end to end on tiny real runs: SAC on each preset (a seed batch), TD3 and
PPO on one each; the records label the family and its inputs; ``evaluate.py --probe`` re-runs the
latest evaluation exactly and measures sensitivity (through a projection too); ``report.py``
groups the figures by family."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from absmask_rl.report import evaluate
from absmask_rl.report.build import build
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import CONF, auroc_of_final_gates, compose_config

TINY = [
    "task=cheetah-run",
    "total_frames=600",
    "eval.interval=300",
    "eval.episodes=2",
    "eval.max_steps=50",
    "logger=none",
    "algo.hidden_sizes=[32,32]",
]
SAC = ["algo.learning_starts=400", "algo.batch_size=32"]
FAMILIES = sorted(p.stem for p in (CONF / "distractors").glob("*.yaml") if p.stem != "none")
LIMITS = {"projection", "state_correlated", "reward_coupled"}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    jobs = {}
    runs = {f"sac-{f}": [*SAC, f"distractors={f}", "batch_seeds=2"] for f in FAMILIES}
    runs["td3-random_walk"] = ["algo=td3", *SAC, "distractors=random_walk"]
    runs["ppo-reward_coupled"] = [
        "algo=ppo",
        "distractors=reward_coupled",
        "eval=default",
        "eval.interval=300",
        "algo.frames_per_batch=300",
        "algo.num_minibatches=3",
        "algo.epochs=2",
    ]
    runs["sac-oracle"] = [*SAC, "distractors=none", "mask=none"]
    for name, overrides in runs.items():
        job = tmp_path_factory.mktemp(name)
        run_experiment(build_experiment(compose_config([*TINY, *overrides]), job))
        jobs[name] = job
    return jobs


def summaries(job: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(job.rglob("summary.json"))]


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_trains_and_labels_its_run(trained, family):
    for s in summaries(trained[f"sac-{family}"]):
        assert s["status"] == "completed" and s["frames"] == 600
        assert s["distractors"]["family"] == family
        assert (s["distractors"]["limit"] is not None) == (family in LIMITS)
        auroc = s["gate_auroc"]["critic"]
        assert auroc == (None if family == "projection" else pytest.approx(auroc_of_final_gates(s, "critic")))
    with open(next(trained[f"sac-{family}"].rglob("evaluations.csv")), newline="") as f:
        header = next(csv.reader(f))
    gates = [c.removeprefix("alpha/critic/") for c in header if c.startswith("alpha/critic/")]
    assert len(gates) == 17 + 40
    if family == "projection":
        assert gates[0] == "mixed[0]"
    elif family == "paper":
        assert gates[17] == "controllable[0]" and gates[37] == "uncontrollable[0]"
    else:
        assert (
            gates[0].startswith("relevant:") and any(":" in g for g in gates[17:]) or family == "projection"
        )


@pytest.mark.slow
@pytest.mark.parametrize("name", ["td3-random_walk", "ppo-reward_coupled"])
def test_td3_and_ppo_train_on_the_new_families(trained, name):
    (s,) = summaries(trained[name])
    assert s["status"] == "completed" and s["distractors"]["family"] == name.split("-", 1)[1]


@pytest.mark.slow
@pytest.mark.parametrize("family", ["projection", "noisy_tv", "marginal", "integrated"])
def test_the_probe_reruns_the_evaluation_exactly_and_measures_sensitivity(trained, family):
    job = trained[f"sac-{family}"]
    assert evaluate.main([str(job), "--probe", "--factors", "2"]) == 0
    for path in sorted(job.rglob("evaluate/evaluation.json")):
        r = json.loads(path.read_text())
        assert r["matches_evaluations_csv"] is True and r["distractors"] == family
        assert set(r["conditions"]) == {"own", "train", "fresh", "shift_x2", "constant"}
        s = r["sensitivity"]
        assert (
            s["distractor"] > 0
            and s["task"] > 0
            and s["relative"] == pytest.approx(s["distractor"] / s["task"])
        )


@pytest.mark.slow
def test_the_report_draws_one_figure_per_family_with_the_oracle_in_each(trained, tmp_path):
    jobs = [trained[n] for n in ("sac-paper", "sac-random_walk", "sac-oracle")]
    report = build(jobs, tmp_path / "report", min_evaluations=2)
    figure1 = [t for t in report.figures if t.startswith("Figure 1")]
    assert figure1 == [
        "Figure 1: SAC, paper distractors, mean over tasks",
        "Figure 1: SAC, random_walk distractors, mean over tasks",
    ]
    with open(tmp_path / "report" / "returns.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {(r["variant"], r["family"]) for r in rows} == {("C", "paper"), ("C", "random_walk"), ("O", "-")}
