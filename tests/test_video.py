"""Videos of evaluation episodes, rendered by MuJoCo headless and decoded back with PyAV:
``eval.video=true`` writes one mp4 per seed and evaluation and logs it (TensorBoard: a strip of
frames); ``evaluate.py --video`` writes one per run, named with its return."""

from __future__ import annotations

import math
from pathlib import Path

import av
import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from absmask_rl.report import evaluate
from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

RUN = [
    "task=cheetah-run",
    "batch_seeds=2",
    "total_frames=600",
    "algo.learning_starts=400",
    "algo.batch_size=32",
    "eval.interval=300",
    "eval.episodes=2",
    "eval.max_steps=20",
    "eval.video=true",
    "eval.video_every=3",
    "logger=tensorboard",
]


def decode(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as video:
        return [f.to_ndarray(format="rgb24") for f in video.decode(video=0)]


@pytest.mark.slow
def test_eval_video_records_each_seeds_first_episode_at_every_evaluation(tmp_path):
    run_experiment(build_experiment(compose_config(RUN), tmp_path))
    for seed in (0, 1):
        run_dir = tmp_path / f"seed{seed}"
        videos = sorted((run_dir / "videos").glob("*.mp4"))
        assert [p.name for p in videos] == ["eval_frame300.mp4", "eval_frame600.mp4"]
        for p in videos:
            frames = decode(p)
            assert len(frames) == math.ceil(20 / 3) and frames[0].shape == (120, 160, 3)
            assert np.ptp(np.stack(frames)) > 0  # a rendered scene, not a blank frame
        (events,) = {p.parent for p in (run_dir / "tensorboard").rglob("events.out.tfevents.*")}
        acc = EventAccumulator(str(events), size_guidance={"images": 0})
        acc.Reload()
        assert [e.step for e in acc.Images("eval/video")] == [300, 600]

    assert evaluate.main([str(tmp_path), "--video", "--video-every", "4", "--video-size", "60", "80"]) == 0
    for seed in (0, 1):
        (video,) = (tmp_path / f"seed{seed}" / "evaluate").glob("episode_own_frame600_return*.mp4")
        frames = decode(video)
        assert len(frames) == math.ceil(20 / 4) and frames[0].shape == (60, 80, 3)


@pytest.mark.slow
def test_eval_video_is_logged_to_wandb_as_a_video(tmp_path):
    overrides = [o for o in RUN if not o.startswith(("batch_seeds", "logger"))] + ["logger=wandb"]
    run_experiment(build_experiment(compose_config(overrides), tmp_path))
    logged = sorted(tmp_path.glob("wandb/offline-run-*/files/media/videos/eval/*.mp4"))
    assert len(logged) == 2  # one per evaluation
    assert all(len(decode(p)) == math.ceil(20 / 3) for p in logged)
