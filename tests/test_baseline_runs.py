"""The baselines end to end on tiny real runs: stochastic gates (SAC; TD3 in a seed batch), group
lasso (SAC; TD3 in a seed batch), the LayerNorm full agent, DeepMDP and DBC (in a seed batch)
complete, and their gates' or relevance scores' records and AUROC are written."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from absmask_rl.run.train import build_experiment, run_experiment
from tests import conftest
from tests.conftest import auroc_of_final_gates, compose_config

TINY = [*conftest.TINY, "task=reacher-hard", "algo.hidden_sizes=[32,32]"]
RUNS = {  # name -> (overrides, the gates or scores recorded)
    "sac-stg": (["mask=stg"], ["critic"]),
    "td3-stg-separate": (
        ["algo=td3", "mask=stg", "mask.routing=separate", "batch_seeds=2"],
        ["actor", "critic"],
    ),
    "sac-group_lasso": (["mask=group_lasso"], ["actor", "critic"]),
    "td3-group_lasso": (["algo=td3", "mask=group_lasso", "batch_seeds=2"], ["actor", "critic"]),
    "sac-group_lasso-weighted": (["mask=group_lasso", "mask.scale=std"], ["actor", "critic"]),
    "sac-layer_norm-none": (["mask=none", "algo.layer_norm=true"], []),
    "sac-critic_ln": (["+method=critic_ln"], ["critic"]),
    "sac-deepmdp": (["mask=none", "aux=deepmdp"], ["encoder"]),
    "sac-dbc": (["mask=none", "aux=dbc", "batch_seeds=2"], ["encoder"]),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RUNS))
def test_a_baseline_trains_and_writes_its_gates(tmp_path, name):
    overrides, masks = RUNS[name]
    summaries = run_experiment(build_experiment(compose_config([*TINY, *overrides]), tmp_path))
    assert all(s["status"] == "completed" for s in summaries)
    for path in sorted(Path(tmp_path).rglob("summary.json")):
        summary = json.loads(path.read_text())
        with open(path.parent / "evaluations.csv", newline="") as f:
            columns = list(next(csv.DictReader(f)))
        assert sorted(summary["gate_auroc"]) == masks
        assert all(summary["gate_auroc"][m] == pytest.approx(auroc_of_final_gates(summary, m)) for m in masks)
        assert all(f"alpha/{m}/relevant:position[0]" in columns for m in masks)
        assert len([c for c in columns if c.startswith("alpha/")]) == len(masks) * 46  # reacher 6 + 20 + 20
