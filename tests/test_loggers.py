"""``logger=tensorboard``: TorchRL's TensorboardLogger writes the same scalars as the other
backends, one event directory per seed of a batch; a resumed run hides what a lost process logged
after its checkpoint. wandb is quiet on the console unless ``logger.verbose=true``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from absmask_rl.run.records import close_logger, make_logger
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import TINY, compose_config


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    (events,) = {p.parent for p in (run_dir / "tensorboard").rglob("events.out.tfevents.*")}
    acc = EventAccumulator(str(events))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


@pytest.mark.slow
def test_a_tensorboard_batch_logs_evaluations_and_losses_per_seed(tmp_path):
    overrides = ["task=reacher-hard", "batch_seeds=2", "logger=tensorboard", "log_interval=100"]
    cfg = compose_config([*TINY, *overrides])
    run_experiment(build_experiment(cfg, tmp_path))
    for seed in (0, 1):
        logged = scalars(tmp_path / f"seed{seed}")
        assert [step for step, _ in logged["eval/return_mean"]] == [300, 600]
        assert logged["train/loss_qvalue"] and logged["train/loss_actor"]
        assert "mask/critic/auroc" in logged


def test_a_resumed_tensorboard_log_hides_what_came_after_the_checkpoint(tmp_path):
    cfg = OmegaConf.create({"logger": {"backend": "tensorboard"}})
    lost = make_logger(cfg, tmp_path, "run")
    for step in (100, 200, 300, 400):
        lost.log_scalar("x", float(step), step=step)
    close_logger(lost)
    resumed = make_logger(cfg, tmp_path, "run", resume_frame=200)
    for step in (300, 400):
        resumed.log_scalar("x", -float(step), step=step)
    close_logger(resumed)
    assert scalars(tmp_path)["x"] == [(100, 100.0), (200, 200.0), (300, -300.0), (400, -400.0)]


WANDB_RUN = """
from omegaconf import OmegaConf
from absmask_rl.run.records import close_logger, make_logger
cfg = OmegaConf.create({{"logger": {{"backend": "wandb", "mode": "offline", "project": "p", "group": None,
                                    "verbose": {verbose}}}}})
logger = make_logger(cfg, {run_dir!r}, "run")
logger.log_scalar("x", 1.0, step=1)
close_logger(logger)
print("our last line")
"""


@pytest.mark.parametrize("verbose", [False, True])
def test_wandb_prints_only_when_asked(tmp_path, verbose):
    env = {k: v for k, v in os.environ.items() if k != "WANDB_SILENT"}  # the suite's own silencing
    code = WANDB_RUN.format(verbose=verbose, run_dir=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    said = [line for line in (proc.stdout + proc.stderr).splitlines() if line.startswith("wandb:")]
    assert bool(said) == verbose, said
    assert list(tmp_path.glob("wandb/offline-run-*"))  # written either way
