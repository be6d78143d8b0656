"""A seed that diverges stops alone (:mod:`absmask_rl.algos.agent`): real runs in which one
seed's critic is set to NaN through the public API, so every update of that seed goes non-finite.

Only the critic is broken: it does not act, so the broken seed keeps acting (and is evaluated)
with a finite policy, as a seed that diverged mid-run would with its frozen one."""

from __future__ import annotations

import csv
import json
import logging
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import ROOT, SCRIPT_ENV, TINY, compose_config
from tests.test_resume import wait_for_checkpoint

OFF_POLICY = [*TINY, "task=reacher-hard", "eval.interval=100", "algo.learning_starts=250", "logger=csv"]
PPO = [
    "algo=ppo",
    "task=reacher-hard",
    "total_frames=600",
    "algo.frames_per_batch=200",
    "algo.num_minibatches=2",
    "algo.epochs=2",
    "eval=default",
    "eval.interval=200",
    "eval.episodes=2",
    "eval.max_steps=100",
    "log_interval=200",
    "logger=csv",
]
CASES = {"sac": ["algo=sac", *OFF_POLICY], "td3": ["algo=td3", *OFF_POLICY], "ppo": PPO}
FIRST_UPDATE = {"sac": 251, "td3": 251, "ppo": 200}  # the frame after which the first update runs


def break_critic(agent, k: int) -> None:
    """Seed ``k``'s critic set to NaN (SAC's and TD3's Q nets stack seeds behind the Q-net dim)."""
    with torch.no_grad():
        if hasattr(agent.loss, "qvalue_network_params"):
            for p in agent.loss.qvalue_network_params.values(True, True):
                p[:, k].fill_(math.nan)
        else:
            for p in agent.loss.critic_network_params.values(True, True):
                p[k].fill_(math.nan)


def actor_state(agent, k: int) -> dict[str, torch.Tensor]:
    return {key: v for key, v in agent.seed_state_dict(k)["loss"].items() if key.startswith("actor_network")}


def evaluations(run_dir: Path) -> list[dict[str, float]]:
    with open(run_dir / "evaluations.csv") as f:
        return [{k: float(v) for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


@pytest.mark.parametrize("algo", list(CASES))
def test_a_diverging_seed_is_frozen_and_the_other_trains_as_if_nothing_happened(tmp_path, algo, caplog):
    overrides = [*CASES[algo], "batch_seeds=2", "seed=4"]
    healthy = build_experiment(compose_config(overrides), tmp_path / "healthy")
    run_experiment(healthy)
    exp = build_experiment(compose_config(overrides), tmp_path / "broken")
    break_critic(exp.agent, 1)
    start = actor_state(exp.agent, 1)
    with caplog.at_level(logging.WARNING):
        summaries = run_experiment(exp)  # no error: one seed is still training
    assert [s["status"] for s in summaries] == ["completed", "diverged"]
    diverged = summary(tmp_path / "broken" / "seed5")
    assert diverged["status"] == "diverged" and diverged["diverged"]["frame"] == FIRST_UPDATE[algo]
    assert "nan" in diverged["diverged"]["losses"].values()
    assert diverged["frames"] == summaries[0]["frames"]  # it was evaluated to the end, frozen
    assert len([r for r in caplog.records if "diverged at frame" in r.getMessage()]) == 1
    for key, value in actor_state(exp.agent, 1).items():  # never stepped by a non-finite gradient
        assert torch.equal(value, start[key]), key
    assert summary(tmp_path / "broken" / "seed4")["status"] == "completed"
    ours, theirs = evaluations(tmp_path / "broken" / "seed4"), evaluations(tmp_path / "healthy" / "seed4")
    assert len(ours) == len(theirs) >= 3
    for a, b in zip(ours, theirs, strict=True):  # seed 4's slices never meet seed 5's
        assert a == pytest.approx(b, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_a_seed_that_diverges_mid_run_keeps_the_policy_it_had_before_that_update(tmp_path, algo, caplog):
    """Its critic broken before update 20 (frame 271: Adam's moments are not zero), with the
    check only at the log row of frame 300: its policy (actor and masks) is the one of update 19,
    exactly (no step coasts on Adam's moments meanwhile), and it is recorded at the frame it
    stopped at, with the losses of the update that stopped it (not of a later one)."""
    exp = build_experiment(compose_config(["algo=" + algo, *OFF_POLICY, "batch_seeds=2", "seed=4"]), tmp_path)
    update, seen, before = exp.agent.update, [], {}

    stopped = {}

    def breaking_update(batch):
        if len(seen) == 20:
            break_critic(exp.agent, 1)
            before.update({key: value.clone() for key, value in policy_state(exp, 1).items()})
        seen.append(None)
        metrics = update(batch)
        if len(seen) == 21:  # the update that stops it: seed 5's losses, as its summary keeps them
            losses = {name: float(metrics[name][1]) for name in metrics.keys() if name.startswith("loss")}
            stopped.update({n: v if math.isfinite(v) else str(v) for n, v in losses.items()})
        return metrics

    exp.agent.update = breaking_update
    with caplog.at_level(logging.WARNING):
        run_experiment(exp)
    assert summary(tmp_path / "seed5")["diverged"]["frame"] == FIRST_UPDATE[algo] + 20
    assert summary(tmp_path / "seed5")["diverged"]["losses"] == stopped and "nan" in stopped.values()
    assert [r.getMessage() for r in caplog.records if "diverged at frame 271" in r.getMessage()]
    after = policy_state(exp, 1)
    assert any(key.startswith("mask/") for key in after)  # the critic's mask, which the policy reads
    for key, value in after.items():
        assert torch.equal(value, before[key]), key


def policy_state(exp, k: int) -> dict[str, torch.Tensor]:
    """What seed ``k``'s policy reads: its actor and every mask (the critic's included: the actor
    sees it detached)."""
    masks = {f"mask/{key}": v[k] for key, v in exp.method.state_dict().items() if v.ndim}
    return {**actor_state(exp.agent, k), **masks}


def test_when_every_seed_diverged_the_run_stops_and_keeps_what_was_logged(tmp_path):
    exp = build_experiment(compose_config(CASES["sac"]), tmp_path)
    break_critic(exp.agent, 0)
    message = r"every seed diverged \(seeds \[0\]; the last at frame 251\)"
    with pytest.raises(FloatingPointError, match=message):
        run_experiment(exp)
    s = summary(tmp_path)
    assert s["status"] == "diverged" and s["diverged"]["frame"] == 251
    assert "FloatingPointError" in s["error"]
    assert [int(r["frame"]) for r in evaluations(tmp_path)] == [100, 200]
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["frame"] == 200  # last evaluated agent


DRIVER = """
import sys
from pathlib import Path
sys.path.insert(0, {root!r})
from tests.conftest import compose_config
from tests.test_divergence import break_critic
from absmask_rl.run.train import build_experiment, run_experiment
exp = build_experiment(compose_config(sys.argv[2:]), Path(sys.argv[1]))
break_critic(exp.agent, 1)
run_experiment(exp)
"""


@pytest.mark.slow
def test_kill_9_then_resume_keeps_the_diverged_seed_frozen(tmp_path):
    """The broken seed's NaN critic is in its checkpoint: a resume that forgot the flag would find
    it diverging again, at a later frame, and write that frame instead."""
    args = ["algo=sac", *OFF_POLICY, "total_frames=1500", "eval.interval=300", "batch_seeds=2", "seed=4"]
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER.format(root=str(ROOT)))
    job = tmp_path / "job"
    proc = subprocess.Popen(
        [sys.executable, str(driver), str(job), *args], env=SCRIPT_ENV, stdout=subprocess.DEVNULL
    )
    try:
        wait_for_checkpoint(job, 600, proc)
    finally:
        proc.kill()  # SIGKILL: no summary of the divergence is written
        proc.wait()
    assert not (job / "seed5" / "summary.json").exists()
    seed5 = torch.load(job / "seed5" / "checkpoint.pt", weights_only=True)
    assert seed5["diverged"]["frame"] == 251
    resumed = subprocess.run(
        [sys.executable, str(ROOT / "run.py"), *args, f"hydra.run.dir={job}", "resume=true"],
        env=SCRIPT_ENV,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "diverged at frame" not in resumed.stderr  # not found again: it was frozen already
    s = summary(job / "seed5")
    assert s["status"] == "diverged" and s["diverged"]["frame"] == 251 and s["frames"] == 1500
    assert summary(job / "seed4")["status"] == "completed"
    final = torch.load(job / "seed5" / "checkpoint.pt", weights_only=True)
    for key, value in seed5["loss"].items():
        if key.startswith("actor_network"):
            assert torch.equal(final["loss"][key], value), key


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_a_frozen_seeds_whole_state_stops_changing_and_the_others_do_not(algo):
    from tests.algos.agents import make_agent
    from tests.algos.test_seed_batch import flat_state

    agent, _, batch = make_agent(algo, "shared", seeds=(0, 1))
    for _ in range(2):  # Adam's moments exist, and move
        agent.update(batch.clone())
    agent.freeze(1, {"frame": 0, "losses": {}})
    frozen, running = flat_state(agent, 1), flat_state(agent, 0)
    for _ in range(4):  # healthy updates: only the hold keeps seed 1 (targets, moments) still
        agent.update(batch.clone())
    after = flat_state(agent, 1)
    # Adam's step count (shared by the seeds) and TD3's last actor loss (a logged metric) move on.
    moving = [key for key in frozen if key.endswith(("/step", "/last_actor_loss"))]
    for key, value in frozen.items():
        if key not in moving:
            assert torch.equal(after[key], value), key
    moved = [key for key, value in flat_state(agent, 0).items() if not torch.equal(value, running[key])]
    assert any("target" in key for key in moved) and any("exp_avg" in key for key in moved)
    assert agent.seed_state_dict(1)["diverged"] == {"frame": 0, "losses": {}}
