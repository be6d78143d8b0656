"""Tasks beyond the paper's twelve, end to end on tiny real runs: dm_control suite tasks and
Gymnasium MuJoCo tasks by name (a seed batch of each backend), their inputs labelled in
``evaluations.csv``; PPO on a terminating task; a seed of a Gymnasium batch equals that seed
alone; ``evaluate.py --probe`` and ``report.py`` on a Gymnasium run."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from absmask_rl.report import evaluate
from absmask_rl.report.build import build
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

TINY = [
    "total_frames=600",
    "eval.interval=300",
    "eval.episodes=2",
    "eval.max_steps=50",
    "logger=none",
    "algo.hidden_sizes=[32,32]",
]
SAC = ["algo.learning_starts=400", "algo.batch_size=32"]
# task -> a label of its first input, as evaluations.csv's gate columns name it
SAC_TASKS = {
    "quadruped-run": "relevant:egocentric_state[0]",
    "humanoid-walk": "relevant:joint_angles[0]",
    "cartpole-swingup": "relevant:position[0]",
    "HalfCheetah-v5": "relevant:qpos[rootz]",
    "Hopper-v5": "relevant:qpos[rootz]",
    "Ant-v5": "relevant:qpos[root.2]",
}
BATCHED = {"quadruped-run", "Hopper-v5"}
PPO = ["algo=ppo", "eval=default", "eval.interval=300", "algo.frames_per_batch=300", "algo.num_minibatches=3"]


def train(job: Path, overrides: list[str]) -> Path:
    run_experiment(build_experiment(compose_config([*TINY, *overrides]), job))
    return job


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    jobs = {}
    for task in SAC_TASKS:
        batch = ["batch_seeds=2"] if task in BATCHED else []
        jobs[f"sac-{task}"] = train(tmp_path_factory.mktemp(task), [f"task={task}", *SAC, *batch])
    alone = ["task=Hopper-v5", *SAC, "seed=1"]
    jobs["sac-Hopper-v5-seed1"] = train(tmp_path_factory.mktemp("alone"), alone)
    jobs["ppo-Hopper-v5"] = train(tmp_path_factory.mktemp("ppo"), ["task=Hopper-v5", *PPO, "algo.epochs=2"])
    return jobs


def rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "evaluations.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


@pytest.mark.slow
@pytest.mark.parametrize("task", list(SAC_TASKS))
def test_a_task_by_name_trains_with_labelled_inputs(trained, task):
    job = trained[f"sac-{task}"]
    run_dirs = sorted(p.parent for p in job.rglob("summary.json"))
    assert len(run_dirs) == (2 if task in BATCHED else 1)
    for run_dir in run_dirs:
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["task"] == task
        table = rows(run_dir)
        assert [r["frame"] for r in table] == ["300", "600"]
        columns = list(table[0])
        assert f"alpha/critic/{SAC_TASKS[task]}" in columns
        assert "alpha/critic/controllable[0]" in columns and "alpha/critic/uncontrollable[19]" in columns


@pytest.mark.slow
def test_ppo_trains_on_a_terminating_task(trained):
    (summary,) = [json.loads(p.read_text()) for p in trained["ppo-Hopper-v5"].rglob("summary.json")]
    assert summary["status"] == "completed" and summary["frames"] == 600


@pytest.mark.slow
def test_a_seed_of_a_gymnasium_batch_equals_that_seed_alone(trained):
    """Its env side exactly (the warm-up's episodes, each ended by a termination at its own step,
    its distractors and evaluation episodes: frame 300), its updates up to float rounding (a
    batched matmul rounds unlike a single one; Hopper's dynamics then amplify it in the returns)."""
    batched, alone = rows(trained["sac-Hopper-v5"] / "seed1"), rows(trained["sac-Hopper-v5-seed1"])
    assert batched[0] == alone[0]
    gates = [k for k in alone[1] if k.startswith("alpha/")]
    assert [float(batched[1][k]) for k in gates] == pytest.approx(
        [float(alone[1][k]) for k in gates], abs=1e-5
    )


@pytest.mark.slow
def test_evaluate_and_report_read_a_gymnasium_run(trained, tmp_path):
    job = trained["sac-Hopper-v5-seed1"]
    assert evaluate.main([str(job), "--probe", "--factors", "2"]) == 0
    result = json.loads((job / "evaluate" / "evaluation.json").read_text())
    assert result["matches_evaluations_csv"] is True
    report = build(
        [trained["sac-Hopper-v5"], trained["sac-quadruped-run"]], tmp_path / "report", min_evaluations=2
    )
    assert report.figures
    aggregates = (tmp_path / "report" / "aggregates.md").read_text()
    assert "Hopper-v5 left out of the aggregates" in aggregates
    with open(tmp_path / "report" / "returns.csv", newline="") as f:
        assert {r["task"] for r in csv.DictReader(f)} == {"Hopper-v5", "quadruped-run"}
