"""``logger=tensorboard``: TorchRL's TensorboardLogger writes the same scalars as the other
backends, one event directory per seed of a batch; a resumed run hides what a lost process logged
after its checkpoint."""

from __future__ import annotations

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
