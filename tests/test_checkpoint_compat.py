"""A job directory of an older run-directory schema is refused in one line naming the version this
release reads, by a resume and by ``evaluate.py`` alike, and is left as it was.

``fixtures/sac_batch_v3`` is a 2-seed SAC job (reacher-hard, 2 + 2 distractors, 400 frames) of
schema 3: its checkpoints carry no job id, its seeds' files are not listed by digest in its job
state, and its replay buffer was written with TorchRL's ``dumps`` (a pickled prefetch state
beside it). Schema 4 tied every state file to its job and stopped reading TorchRL's replay
metadata, so such a job cannot be resumed exactly by this release: one line says so rather than a
partial resume. A job of the previous schema (4: every file with its checksum trailer) is refused
the same way: a release reads its own version only.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from absmask_rl.report import evaluate
from absmask_rl.run import checkpoint
from absmask_rl.run.checkpoint import SCHEMA_VERSION, CheckpointError
from absmask_rl.run.train import train
from tests.conftest import compose_config

FIXTURES = Path(__file__).parent / "fixtures"
JOB = FIXTURES / "sac_batch_v3"
OVERRIDES = [
    "algo=sac",
    "task=reacher-hard",
    "batch_seeds=2",
    "algo.hidden_sizes=[16,16]",
    "algo.learning_starts=200",
    "algo.batch_size=16",
    "eval.interval=200",
    "eval.episodes=2",
    "eval.max_steps=50",
    "log_interval=100",
    "logger=none",
    "distractors.n_controllable=2",
    "distractors.n_uncontrollable=2",
]


@pytest.fixture
def old_job(tmp_path: Path) -> Path:
    job = tmp_path / "job"
    shutil.copytree(JOB, job)
    return job


def digests(job: Path) -> dict[str, str]:
    return {
        str(p.relative_to(job)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(job.rglob("*"))
        if p.is_file() and p.name != "trainer.lock"
    }


def test_an_older_job_is_refused_by_a_resume_naming_the_version(old_job: Path) -> None:
    before = digests(old_job)
    cfg = compose_config([*OVERRIDES, "total_frames=600", "resume=true"])
    with pytest.raises(CheckpointError) as e:
        train(cfg, old_job)
    message = str(e.value)
    assert "job_state.pt has schema version 3" in message and f"schema {SCHEMA_VERSION} only" in message
    assert "\n" not in message
    assert digests(old_job) == before


def test_an_older_job_is_refused_by_evaluate_naming_the_version(old_job: Path, capsys) -> None:
    before = digests(old_job)
    assert evaluate.main([str(old_job)]) == 2
    err = capsys.readouterr().err
    assert "schema version 3" in err and f"schema {SCHEMA_VERSION} only" in err
    assert digests(old_job) == before


def test_a_job_of_the_previous_schema_is_refused_naming_both_versions(old_job: Path) -> None:
    (old_job / "job_state.pt").write_bytes(
        checkpoint._serialized({"schema_version": SCHEMA_VERSION - 1, "frame": 400, "config": ""})
    )
    before = digests(old_job)
    cfg = compose_config([*OVERRIDES, "total_frames=600", "resume=true"])
    with pytest.raises(CheckpointError) as e:
        train(cfg, old_job)
    message = str(e.value)
    assert f"job_state.pt has schema version {SCHEMA_VERSION - 1}; " in message
    assert f"this version reads schema {SCHEMA_VERSION} only" in message and "\n" not in message
    assert digests(old_job) == before
    assert evaluate.main([str(old_job)]) == 2
