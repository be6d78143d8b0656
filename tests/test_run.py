"""End to end: ``run.py`` on real DMC physics writes the documented run-directory files."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from absmask_rl.run.train import build_experiment, close_experiment, run_experiment, startup_line
from tests.conftest import TINY, auroc_of_final_gates, compose_config, run_script


def run_cli(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    return run_script("run.py", args, tmp_path)


def run_dirs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.rglob("summary.json"))


def read_evaluations(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "evaluations.csv") as f:
        return list(csv.DictReader(f))


PPO_TINY = ["algo.frames_per_batch=300", "algo.num_minibatches=3", "algo.epochs=2"]
ALGO_TINY = {"sac": [], "td3": [], "ppo": PPO_TINY}
LOSS_LOG = {"sac": "loss_qvalue", "td3": "loss_qvalue", "ppo": "loss_critic"}


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(ALGO_TINY))
def test_run_writes_config_logs_checkpoint_table_and_summary(tmp_path, algo):
    out = tmp_path / "run"
    off_policy_only = ("algo.", "eval.episodes", "eval.max_steps")
    tiny = [o for o in TINY if algo != "ppo" or not o.startswith(off_policy_only)]
    args = [f"algo={algo}", "task=reacher-hard", "mask=critic", "seed=3", *tiny, *ALGO_TINY[algo]]
    if algo == "ppo":  # the paper's PPO protocol: training-episode returns (reacher episodes are 1000 steps)
        args += ["total_frames=2100", "eval.interval=1200"]
    proc = run_cli([*args, "logger=csv", f"hydra.run.dir={out}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "frame" in proc.stderr  # the progress bar

    cfg = OmegaConf.load(out / "config.yaml")
    assert cfg.seed == 3 and cfg.task.name == "reacher-hard" and cfg.algo.name == algo
    assert cfg.mask.mode == "critic"  # the command line beats an algo's default mask
    assert "${" not in (out / "config.yaml").read_text()  # resolved

    assert (out / "logs" / "scalars" / "train" / f"{LOSS_LOG[algo]}.csv").exists()
    assert (out / "logs" / "scalars" / "mask" / "critic" / "uncontrollable.csv").exists()
    assert (out / "logs" / "scalars" / "mask" / "critic" / "auroc.csv").exists()

    state = torch.load(out / "checkpoint.pt", weights_only=True)
    assert {"loss", "method", "optimizers"} <= set(state)
    assert state["method"]["masks.critic.phi"].shape == (1, 6 + 40)  # the seed dimension, size 1
    assert state["distractors"]["train"]["weight"].shape == (20, 2)

    rows = read_evaluations(out)
    frames = [1200, 2100] if algo == "ppo" else [300, 600]
    assert [int(r["frame"]) for r in rows] == frames
    labels = [c for c in rows[0] if c.startswith("alpha/")]
    assert len(labels) == 46 and labels[0] == "alpha/critic/relevant:position[0]"
    assert labels[-1] == "alpha/critic/uncontrollable[19]"
    assert all(int(r["episodes"]) == (1 if algo == "ppo" else 2) for r in rows)

    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["schema_version"] == 6
    job_state = torch.load(out / "job_state.pt", weights_only=True)  # plain tensors and containers
    assert job_state["frame"] == frames[-1] and job_state["schema_version"] == 6
    assert (out / "replay" / "storage").is_dir() == (algo != "ppo")  # the memory-mapped replay
    assert summary["frames"] == frames[-1] and summary["evaluations"] == 2 and summary["algo"] == algo
    assert summary["final_return"] == pytest.approx(float(rows[-1]["return_mean"]))
    assert summary["best_return"] == pytest.approx(max(float(r["return_mean"]) for r in rows))
    assert set(summary["final_alpha"]["critic"]) == {c.removeprefix("alpha/critic/") for c in labels}
    assert set(summary["alpha_group_mean"]["critic"]) == {
        "relevant",
        "controllable",
        "uncontrollable",
        "distractor",
    }
    assert [c for c in rows[0] if c.startswith("alpha_mean/")] == [
        f"alpha_mean/critic/{g}" for g in ("relevant", "controllable", "uncontrollable", "distractor")
    ]
    probe = summary["input_sensitivity"]  # PPO's default eval=training has no evaluation env
    assert (
        probe is None
        if algo == "ppo"
        else set(probe) == {"states", "policy", "critic_0", "critic_1", "per_input"}
    )
    assert summary["frames_per_s"] > 0 and summary["wall_time_s"] > 0
    assert summary["gate_auroc"]["critic"] == pytest.approx(auroc_of_final_gates(summary, "critic"))
    # The mask trained: its final gates are no longer all at their initial 0.5.
    assert max(abs(a - 0.5) for a in summary["final_alpha"]["critic"].values()) > 1e-4


@pytest.mark.slow
def test_wandb_offline_and_multirun_sweep_of_seed_batches(tmp_path):
    """``-m mask=none,separate batch_seeds=2``: two jobs of two seeds, one wandb run per seed."""
    sweep = tmp_path / "sweep"
    args = [
        "-m",
        "mask=none,separate",
        "seed=0",
        "batch_seeds=2",
        *[o for o in TINY if not o.startswith("logger")],
        "logger=wandb",
        "total_frames=450",
        "eval.interval=450",
        f"hydra.sweep.dir={sweep}",
    ]
    proc = run_cli(args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / ".hydra").exists())
    assert len(jobs) == 2
    dirs = run_dirs(sweep)
    assert [d.relative_to(sweep).parts[1] for d in dirs] == ["seed0", "seed1"] * 2
    masks = sorted(json.loads((d / "summary.json").read_text())["mask"] for d in dirs)
    assert masks == ["none", "none", "separate", "separate"]
    for d in dirs:
        assert list((d / "wandb").glob("offline-run-*")), "wandb did not write an offline run per seed"
    separate = next(d for d in dirs if "separate" in d.parent.name)
    columns = read_evaluations(separate)[0].keys()
    assert any(c.startswith("alpha/actor/") for c in columns) and any(
        c.startswith("alpha/critic/") for c in columns
    )
    none = next(d for d in dirs if "none" in d.parent.name)
    assert not any(c.startswith("alpha/") for c in read_evaluations(none)[0])
    # wandb's links in each seed's folder do not make the jobs unreadable: evaluate.py reads them.
    evaluated = run_script("evaluate.py", [str(sweep), "--episodes", "1"], tmp_path)
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
    written = sorted(p.parent.parent.name for p in sweep.rglob("evaluate/evaluation.json"))
    assert written == ["seed0", "seed0", "seed1", "seed1"]


@pytest.mark.slow
def test_help_lists_config_groups_and_choices(tmp_path):
    proc = run_cli(["--help"], tmp_path)
    assert proc.returncode == 0
    for line in (
        "mask: actor, critic, group_lasso, madi, none, separate, shared, stg",
        "aux: dbc, deepmdp, none",
        "method: critic, critic_ln, dbc, deepmdp, full, group_lasso, layer_norm, stg",
        "distractors: gaussian, integrated, marginal, noisy_tv, none, ou, paper, projection, random_walk, "
        "reward_coupled, state_correlated, switching",
        "eval: default, paper",
    ):
        assert line in proc.stdout
    assert "reacher-hard" in proc.stdout
    assert all(name in proc.stdout for name in ("quadruped-run", "dog-trot", "Hopper-v5", "gym"))
    assert "study:" not in proc.stdout  # the section-6 studies have their own entry point and config tree


@pytest.mark.slow
def test_bad_value_fails_before_any_env_is_built(tmp_path):
    proc = run_cli(["mask.temperature=0", f"hydra.run.dir={tmp_path / 'bad'}"], tmp_path)
    assert proc.returncode != 0
    assert "mask.temperature=0" in proc.stderr and "must be a finite number > 0" in proc.stderr
    assert not (tmp_path / "bad" / "evaluations.csv").exists()


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(ALGO_TINY))
def test_same_seed_same_run(tmp_path, algo):
    tiny = [
        o for o in TINY if algo != "ppo" or not o.startswith(("algo.", "eval.episodes", "eval.max_steps"))
    ]
    overrides = [f"algo={algo}", "mask=critic", "task=reacher-hard", *tiny, *ALGO_TINY[algo]]
    results = []
    for i in range(2):
        run_experiment(build_experiment(compose_config([*overrides, "seed=5"]), tmp_path / str(i)))
        state = torch.load(tmp_path / str(i) / "checkpoint.pt", weights_only=True)
        results.append(state["method"]["masks.critic.phi"])
    torch.testing.assert_close(results[0], results[1], rtol=0, atol=0)
    assert (results[0] != 0).any()  # the mask trained, so equality is not trivial


@pytest.mark.slow
def test_paper_protocol_evaluates_after_every_training_episode(tmp_path):
    # reacher episodes are 1000 steps: one evaluation at the end of the first episode, one final.
    tiny = [o for o in TINY if not o.startswith("eval.")]
    overrides = [*tiny, "task=reacher-hard", "eval=paper", "eval.episodes=2", "eval.max_steps=20"]
    overrides += ["total_frames=1100", "algo.learning_starts=1000"]
    (summary,) = run_experiment(build_experiment(compose_config(overrides), tmp_path))
    rows = read_evaluations(tmp_path)
    assert [int(r["frame"]) for r in rows] == [1000, 1100]
    assert summary["evaluations"] == 2 and all(int(r["episodes"]) == 2 for r in rows)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_a_seed_batch_writes_one_complete_run_directory_per_seed(tmp_path, algo):
    out = tmp_path / "job"
    tiny = [o for o in TINY if algo != "ppo" or not o.startswith("algo.")]
    ppo = ["eval=default", "mask=critic", *PPO_TINY] if algo == "ppo" else []  # evaluated on its own env
    args = [f"algo={algo}", "task=reacher-hard", "seed=3", "batch_seeds=2", *tiny, *ppo, "logger=csv"]
    proc = run_cli([*args, f"hydra.run.dir={out}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 seeds" in proc.stderr  # the progress bar shows the batch
    assert run_dirs(out) == [out / "seed3", out / "seed4"]
    states, alphas = [], []
    for seed in (3, 4):
        d = out / f"seed{seed}"
        assert OmegaConf.load(d / "config.yaml").seed == seed
        summary = json.loads((d / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["seed"] == seed and summary["frames"] == 600
        rows = read_evaluations(d)
        assert [int(r["frame"]) for r in rows] == [300, 600] and all(int(r["episodes"]) == 2 for r in rows)
        assert (d / "logs" / "scalars" / "train" / f"{LOSS_LOG[algo]}.csv").exists()  # logged per seed
        state = torch.load(d / "checkpoint.pt", weights_only=True)
        assert state["frame"] == 600 and state["method"]["masks.critic.phi"].shape == (1, 46)
        states.append(state)
        alphas.append(summary["final_alpha"]["critic"])
    for key in ("weight", "bias", "mean"):
        assert not torch.allclose(
            states[0]["distractors"]["train"][key], states[1]["distractors"]["train"][key]
        )
    assert alphas[0] != alphas[1]


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "batch_seeds"), [("sac", 2), ("td3", 1)])
def test_madi_runs_write_every_file_with_the_maskers_gates(tmp_path, algo, batch_seeds):
    out = tmp_path / "job"
    args = [
        f"algo={algo}",
        "task=reacher-hard",
        "mask=madi",
        f"batch_seeds={batch_seeds}",
        *TINY,
        "logger=csv",
    ]
    proc = run_cli([*args, f"hydra.run.dir={out}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    dirs = run_dirs(out)
    assert len(dirs) == batch_seeds
    finals = []
    for d in dirs:
        rows = read_evaluations(d)
        assert [int(r["frame"]) for r in rows] == [300, 600]
        gates = [c for c in rows[0] if c.startswith("alpha/")]
        assert len(gates) == 46 and gates[0] == "alpha/madi/relevant:position[0]"
        assert any(rows[0][c] != rows[1][c] for c in gates)  # the masker trained between the two
        assert all(float(r["gate_spread/madi"]) > 0 for r in rows)  # the gate varies with the state
        summary = json.loads((d / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["mask"] == "madi"
        assert set(summary["final_alpha"]["madi"]) == {c.removeprefix("alpha/madi/") for c in gates}
        assert summary["alpha_group_mean"]["madi"]["uncontrollable"] is not None
        assert summary["final_gate_spread"]["madi"] == pytest.approx(float(rows[-1]["gate_spread/madi"]))
        for group in ("relevant", "uncontrollable", "spread"):
            assert (d / "logs" / "scalars" / "mask" / "madi" / f"{group}.csv").exists()
        state = torch.load(d / "checkpoint.pt", weights_only=True)
        assert state["method"]["masks.madi.net.layers.0.weight"].shape == (1, 46, 64)  # a seed's masker
        finals.append(summary["final_alpha"]["madi"])
    if batch_seeds == 2:
        assert finals[0] != finals[1]


def test_the_startup_line_says_what_the_run_is_before_anything_else():
    cfg = compose_config(["algo=td3", "task=walker-walk", "mask=actor", "batch_seeds=3", "seed=2"])
    line = startup_line(cfg, Path("outputs/job"))
    for part in (
        "outputs/job: td3 on walker-walk, mask=actor",
        "20 controllable + 20 uncontrollable",
        "seeds 2, 3, 4",
        "1000000 frames, device cpu, precision fp32",
        "wandb offline (no account needed",
    ):
        assert part in line, (part, line)
    assert "logger csv" in startup_line(compose_config(["logger=csv"]), Path("j"))


def test_the_progress_bar_says_warm_up_until_learning_starts(tmp_path):
    overrides = [*TINY, "task=reacher-hard", "batch_seeds=2", "eval.interval=10000"]  # no evaluation
    exp = build_experiment(compose_config(overrides), tmp_path)
    try:
        assert exp.monitor.bar.desc.startswith("2 seeds warm-up")
        exp.monitor.after_batch(exp.train_env.rollout(1).unsqueeze(-1), 400)  # learning_starts: 400
        assert exp.monitor.bar.desc.startswith("2 seeds") and "warm-up" not in exp.monitor.bar.desc
    finally:
        close_experiment(exp)
