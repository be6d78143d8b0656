"""``evaluate.py`` on tiny real runs: it re-runs a checkpoint's latest evaluation exactly (SAC,
PPO, a seed batch), refuses what it cannot read with one line, and its probe measures a policy
that ignores the distractors as insensitive to them (and one that does not as sensitive)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from absmask_rl.report import evaluate
from absmask_rl.report.build import build
from absmask_rl.run import checkpoint
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

CHEETAH = [
    "task=cheetah-run",  # dense rewards: every episode's return differs
    "total_frames=600",
    "eval.interval=300",
    "eval.episodes=3",
    "eval.max_steps=50",
    "logger=none",
]
SAC = ["algo.learning_starts=400", "algo.batch_size=32"]
RUNS = {
    "sac": [*SAC, "mask=critic"],
    "sac-batch_seeds=2": [*SAC, "mask=critic", "batch_seeds=2"],
    "ppo": [
        "algo=ppo",
        "eval=default",  # PPO's default protocol has no evaluation env
        "eval.interval=300",
        "eval.episodes=3",
        "eval.max_steps=50",
        "algo.frames_per_batch=300",
        "algo.num_minibatches=3",
        "algo.epochs=2",
    ],
    "ppo-training": ["algo=ppo", "algo.frames_per_batch=300", "algo.num_minibatches=3", "algo.epochs=2"],
    "sac-mask=none": [*SAC, "mask=none"],
    # the baselines with state beyond the paper's: an encoder and its target, group lasso's scores
    "sac-dbc-batch_seeds=2": [*SAC, "mask=none", "aux=dbc", "batch_seeds=2"],
    "td3-group_lasso": [*SAC, "algo=td3", "mask=group_lasso"],
}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    jobs = {}
    for name, overrides in RUNS.items():
        job = tmp_path_factory.mktemp(name)
        run_experiment(build_experiment(compose_config([*CHEETAH, *overrides]), job))
        jobs[name] = job
    return jobs


def results(job: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(job.rglob("evaluate/evaluation.json"))]


REPRODUCED = ["sac", "sac-batch_seeds=2", "ppo", "sac-dbc-batch_seeds=2", "td3-group_lasso"]


@pytest.mark.slow
def test_a_run_evaluated_on_its_training_episodes_is_evaluated_by_eval_default(trained, capsys):
    """PPO's own protocol (``eval=training``) has no evaluation env to rebuild: the evaluation is
    ``eval=default``'s, so there is no recorded row to compare it with."""
    assert evaluate.main([str(trained["ppo-training"]), "--episodes", "2"]) == 0
    (r,) = results(trained["ppo-training"])
    assert r["matches_evaluations_csv"] is None and r["checkpoint_frame"] == 600
    assert len(r["conditions"]["eval"]["returns"]) == 2
    assert " eval " in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("name", REPRODUCED)
def test_evaluate_reproduces_the_last_evaluation_exactly(trained, name, capsys):
    assert evaluate.main([str(trained[name])]) == 0
    out = results(trained[name])
    assert len(out) == (2 if "batch" in name else 1)  # every seed of a batch
    for r in out:
        assert r["matches_evaluations_csv"] is True and r["checkpoint_frame"] == 600
        assert len(set(r["conditions"]["own"]["returns"])) == 3  # three different episodes
    assert "= evaluations.csv" in capsys.readouterr().out


@pytest.mark.slow
def test_a_different_episode_count_is_a_new_evaluation(trained):
    assert evaluate.main([str(trained["sac"]), "--episodes", "2"]) == 0
    (r,) = results(trained["sac"])
    assert set(r["conditions"]) == {"eval"} and r["matches_evaluations_csv"] is None
    assert len(r["conditions"]["eval"]["returns"]) == 2


@pytest.mark.slow
def test_what_cannot_be_evaluated_is_one_line_and_exit_2(trained, tmp_path, capsys):
    assert evaluate.main([str(tmp_path)]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert evaluate.main([str(trained["sac"]), "--frame", "300"]) == 2
    assert "frame 300 is not kept" in capsys.readouterr().err
    old = tmp_path / "old"
    old.mkdir()
    state = checkpoint._load(trained["sac"] / "job_state.pt")
    (old / "job_state.pt").write_bytes(checkpoint._serialized({**state, "schema_version": 2}))
    (old / "config.yaml").write_text((trained["sac"] / "config.yaml").read_text())
    assert evaluate.main([str(old)]) == 2
    assert "schema version 2" in capsys.readouterr().err


@pytest.mark.slow
def test_the_probe_finds_a_policy_blind_to_the_distractors_insensitive(trained, tmp_path):
    """The critic's mask set by hand to 0 on every distractor (the actor sees it too): actions do
    not depend on the distractors, so the sensitivity is exactly 0 and every condition's episodes
    have the same returns, whatever the distractors' parameters."""
    blind = tmp_path / "blind"
    blind.mkdir()
    for f in ("config.yaml", "evaluations.csv", "job_state.pt", "summary.json"):
        (blind / f).write_bytes((trained["sac"] / f).read_bytes())
    state = checkpoint._load(trained["sac"] / "checkpoint.pt")
    phi = state["method"]["masks.critic.phi"]
    phi[:, -40:] = -1e4  # the 20 + 20 distractors follow the task's inputs: alpha = sigmoid(-1e4) = 0
    state["method"]["masks.critic.phi"] = phi
    data = checkpoint._serialized(state)
    (blind / "checkpoint.pt").write_bytes(data)
    job = checkpoint._load(blind / "job_state.pt")  # committed with the edited file, as a forger would
    (blind / "job_state.pt").write_bytes(
        checkpoint._serialized({**job, "checkpoints": [checkpoint._digest(data)]})
    )
    assert evaluate.main([str(blind), "--probe"]) == 0
    (r,) = results(blind)
    assert r["sensitivity"]["distractor"] == 0.0 and r["sensitivity"]["relative"] == 0.0
    s = r["input_sensitivity"]  # the policy and both critics read the distractors through the mask
    for network in ("policy", "critic_0", "critic_1"):
        assert s[network]["distractor"] == 0.0 and s[network]["relevant"] > 0
        assert s[network]["ratio"] == {"controllable": 0.0, "uncontrollable": 0.0, "distractor": 0.0}
    returns = {name: c["returns"] for name, c in r["conditions"].items() if name != "own"}
    assert set(returns) == {"train", "fresh", "shift_x2", "shift_x5", "constant"}
    assert all(v == returns["train"] for v in returns.values())

    assert evaluate.main([str(trained["sac-mask=none"]), "--probe"]) == 0
    (seen,) = results(trained["sac-mask=none"])
    assert seen["sensitivity"]["distractor"] > 0 and seen["sensitivity"]["relative"] > 0
    assert all(
        seen["input_sensitivity"]["policy"]["ratio"][g] > 0 for g in ("controllable", "uncontrollable")
    )

    build([blind, trained["sac-mask=none"]], tmp_path / "report")  # the report's robustness table
    table = (tmp_path / "report" / "robustness.md").read_text()
    assert "| sac | cheetah-run | C |" in table and "| sac | cheetah-run | D |" in table
    assert "0.000 [0.000, 0.000] |" in table  # C's sensitivity
    assert (tmp_path / "report" / "robustness_sac.png").exists()
    assert "Robustness to distractor shifts" in (tmp_path / "report" / "report.md").read_text()


GL_SCORES = Path(__file__).resolve().parents[1] / "scripts" / "group_lasso_scores.py"


def gl_scores(path: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, str(GL_SCORES), str(path)]
    return subprocess.run(command, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_the_group_lasso_decomposition_multiplies_back_to_the_recorded_score(trained):
    """scripts/group_lasso_scores.py: its "score" AUROCs are the ones summary.json recorded."""
    job = trained["td3-group_lasso"]
    proc = gl_scores(job)
    assert proc.returncode == 0, proc.stderr
    (row,) = [line for line in proc.stdout.splitlines() if line.startswith(str(job))]
    sd, actor, critic = row.split("  ", 2)[2].split(" | ")
    recorded = json.loads(next(job.rglob("summary.json")).read_text())["gate_auroc"]
    assert float(actor.split(", ")[1]) == pytest.approx(recorded["actor"], abs=1e-3)
    assert float(critic.split(", ")[1]) == pytest.approx(recorded["critic"], abs=1e-3)
    assert 0.0 <= float(sd) <= 1.0


@pytest.mark.slow
def test_the_group_lasso_decomposition_refuses_what_it_cannot_read_in_one_line(trained, tmp_path):
    for path, says in ((tmp_path, "error: no checkpoint"), (trained["sac"], "error: no group-lasso job")):
        proc = gl_scores(path)
        one_line = proc.stderr.count("\n") == 1
        assert proc.returncode == 2 and proc.stderr.startswith(says) and one_line, proc.stderr


def test_the_table_shows_whole_run_names(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    inside = str(tmp_path / "multirun" / "2026-12-24" / "05-00-00" / "3_sac_cheetah-run_critic_seed0")
    outside = "/elsewhere/" + "a_long_job_directory_name_" * 3 + "seed1"
    own = {"own": {"ci95": [1.0, 2.0], "mean": 1.5}}
    rows = [
        {
            "run_dir": d,
            "conditions": own,
            "matches_evaluations_csv": True,
            "checkpoint_frame": 600,
            "sensitivity": None,
        }
        for d in (inside, outside)
    ]
    evaluate.print_table(rows)
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith("multirun/2026-12-24/05-00-00/3_sac_cheetah-run_critic_seed0 ")
    assert lines[2].startswith(outside + " ") and "= evaluations.csv" in lines[2]
    assert len({line.index("600") for line in lines[1:]}) == 1  # the columns line up
    assert "[    1.00,     2.00]" in lines[1]


def test_one_episode_has_no_interval_and_the_table_says_so(capsys):
    (low, high) = evaluate.interval(torch.tensor([3.0]))
    assert math.isnan(low) and math.isnan(high)
    row = {"run_dir": "/r", "matches_evaluations_csv": None, "checkpoint_frame": 600, "sensitivity": None}
    evaluate.print_table([{**row, "conditions": {"own": {"ci95": [low, high], "mean": 3.0}}}])
    shown = capsys.readouterr().out.splitlines()[1]
    assert "n/a (1 episode)" in shown and "nan" not in shown


@pytest.mark.parametrize("device", ["tpu", "cuda"])
def test_a_device_run_py_refuses_is_refused_before_any_run_is_read(device, tmp_path, capsys):
    """As ``run.py device=...`` refuses it; torch failed only once the agent was built, with a
    traceback (``AssertionError: Torch not compiled with CUDA enabled``)."""
    if device == "cuda" and torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    with pytest.raises(SystemExit) as e:
        evaluate.main([str(tmp_path / "not read"), "--device", device])
    assert e.value.code == 2
    rule = "must be 'cpu', 'cuda' or 'cuda:N'" if device == "tpu" else "CUDA is not available on this machine"
    last = capsys.readouterr().err.strip().splitlines()[-1]  # argparse's usage, then its error line
    assert last.endswith(f"error: --device={device!r} is invalid: {rule}"), last


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_a_run_trained_on_a_gpu_is_skipped_in_one_line_on_a_machine_without_one(tmp_path, capsys):
    small = ["total_frames=300", "eval.interval=300", "eval.episodes=1", "eval.max_steps=10", "logger=none"]
    job = tmp_path / "gpu-run"
    run_experiment(
        build_experiment(compose_config([*small, "algo.learning_starts=200", "algo.batch_size=16"]), job)
    )
    config = job / "config.yaml"
    config.write_text(config.read_text().replace("\ndevice: cpu\n", "\ndevice: cuda\n"))  # as on a GPU node
    assert evaluate.main([str(job)]) == 2
    err = capsys.readouterr().err
    assert f"error: skipped {job}: the run's device='cuda' is invalid here: CUDA is not available" in err
    assert "(give --device cpu)" in err and "Traceback" not in err
    assert evaluate.main([str(job), "--device", "cpu"]) == 0
