"""A full disk and a corrupt replay buffer, for real: jobs on a small ``tmpfs`` of their own
(mounting one needs root, as CI has; skipped otherwise), and bytes overwritten in a checkpointed
replay buffer's files."""

from __future__ import annotations

import contextlib
import csv
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from absmask_rl.run import checkpoint
from absmask_rl.run.checkpoint import ReplayCorruptError
from absmask_rl.run.jobs import DISK_FULL_EXIT
from absmask_rl.run.train import train
from tests.conftest import compose_config, run_without_traceback
from tests.test_checkpoint_compat import OVERRIDES

pytestmark = pytest.mark.slow

JOB = [*[o for o in OVERRIDES if o != "logger=none"], "logger=csv", "total_frames=400"]


@contextlib.contextmanager
def tmpfs(where: Path, size: int) -> Iterator[Path]:
    where.mkdir(parents=True)
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (CI runs as root)")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def used_bytes(path: Path) -> int:
    st = os.statvfs(path)
    return (st.f_blocks - st.f_bfree) * st.f_frsize


def rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def checkpoint_bytes(job: Path) -> int:
    return sum(p.stat().st_size for p in [job / checkpoint.JOB_STATE, *job.glob("seed*/checkpoint.pt")])


def test_a_disk_that_fills_during_a_checkpoint_is_one_line_and_loses_nothing(tmp_path: Path) -> None:
    # Measured on a tmpfs of the same kind: what the whole job takes, and one checkpoint's size.
    with tmpfs(tmp_path / "big", 256 * 2**20) as big:
        result = run_without_traceback([*JOB, f"hydra.run.dir={big / 'job'}"], tmp_path)
        assert result.returncode == 0, result.stderr[-3000:]
        full_job, one_checkpoint = used_bytes(big), checkpoint_bytes(big / "job")
        shutil.copytree(big / "job", tmp_path / "uninterrupted")
    # The frame-400 checkpoint needs a second checkpoint's room beside the frame-200 one: give it half.
    with tmpfs(tmp_path / "small", full_job + one_checkpoint // 2) as small:
        job = small / "job"
        result = run_without_traceback([*JOB, f"hydra.run.dir={job}"], tmp_path)
        assert result.returncode == DISK_FULL_EXIT, (result.returncode, result.stderr[-3000:])
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr[-3000:]
        assert "No space left on device" in errors[0] and "needed" in errors[0] and "resume=true" in errors[0]
        assert not list(job.rglob("*.partial")) and not list(job.rglob(".*.tmp"))
        job_state, _ = checkpoint.load(job, [job / "seed0", job / "seed1"])
        assert job_state["frame"] == 200  # the previous checkpoint, committed and loadable
        moved = tmp_path / "moved"
        shutil.copytree(job, moved)
    result = run_without_traceback([*JOB, "resume=true", f"hydra.run.dir={moved}"], tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    for s in (0, 1):
        got = rows(moved / f"seed{s}" / "evaluations.csv")
        assert [r["frame"] for r in got] == ["200", "400"]
        assert got == rows(tmp_path / "uninterrupted" / f"seed{s}" / "evaluations.csv")


def test_a_replay_buffer_the_disk_cannot_hold_fails_at_start_naming_its_size(tmp_path: Path) -> None:
    """Without its blocks reserved, the buffer's memory map would fill the disk hours in and the
    process die of SIGBUS (exit -7) at the page fault."""
    with tmpfs(tmp_path / "small", 512 * 1024) as small:
        big_buffer = [*JOB, "total_frames=200000", "batch_seeds=8", "eval.interval=100000"]
        big_buffer += ["algo.learning_starts=100000", f"hydra.run.dir={small / 'job'}"]  # no checkpoint
        result = run_without_traceback(big_buffer, tmp_path)
        assert result.returncode == DISK_FULL_EXIT, (result.returncode, result.stderr[-3000:])
        (error,) = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert "replay/storage/" in error and ".memmap" in error and "MiB needed" in error, error


def corrupt(path: Path, offset: int, n: int) -> None:
    """Overwrite ``n`` bytes at ``offset`` with themselves, the lowest bit of each 4-byte word
    flipped: a change no reader would notice (finite values, so the run could go on training on
    them), which is what the checksums are for."""
    with open(path, "r+b") as f:
        f.seek(offset)
        data = bytearray(f.read(n))
        for i in range(0, len(data), 4):
            data[i] ^= 1
        f.seek(offset)
        f.write(data)


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory) -> Path:
    job = tmp_path_factory.mktemp("checkpointed") / "job"
    train(compose_config([*JOB, "logger=none", "total_frames=200"]), job)
    return job


@pytest.mark.parametrize(
    ("file", "row_bytes"),
    [("observation.memmap", 2 * 10 * 4), ("action.memmap", 2 * 2 * 4), ("next/reward.memmap", 2 * 4)],
)
def test_a_corrupt_replay_file_is_named_with_its_rows_and_replay_check_false_accepts_it(
    checkpointed: Path, tmp_path: Path, file: str, row_bytes: int
) -> None:
    job = tmp_path / "job"
    shutil.copytree(checkpointed, job)
    storage = job / "replay" / "storage"
    corrupt(storage / file, offset=row_bytes * 150, n=row_bytes * 3)  # rows 150-152
    cfg = compose_config([*JOB, "logger=none", "total_frames=400", "resume=true"])
    with pytest.raises(ReplayCorruptError, match=rf"replay/storage/{file} rows 0-199"):
        train(cfg, job)
    result = run_without_traceback(
        [*JOB, "logger=none", "total_frames=400", "resume=true", f"hydra.run.dir={job}"], tmp_path
    )
    assert result.returncode == 2 and f"replay/storage/{file} rows 0-199" in result.stderr
    assert "replay_check=false" in result.stderr
    summaries = train(
        compose_config([*JOB, "logger=none", "total_frames=400", "resume=true", "replay_check=false"]), job
    )
    assert [s["frames"] for s in summaries] == [400, 400]


def test_an_intact_replay_passes_and_the_checksums_cover_every_file(checkpointed: Path) -> None:
    state = torch.load(checkpointed / checkpoint.JOB_STATE, weights_only=True)["replay"]
    names = set(state["checksums"]["crcs"])
    files = {
        str(p.relative_to(checkpointed / "replay" / "storage"))
        for p in (checkpointed / "replay").rglob("*.memmap")
    }
    assert names == files, (names, files)
    assert all(len(c) == 1 for c in state["checksums"]["crcs"].values())  # 200 rows: one block


@pytest.mark.parametrize("damage", ["truncated", "deleted"])
def test_a_truncated_or_missing_replay_file_is_one_line_and_exit_2(
    checkpointed: Path, tmp_path: Path, damage: str
) -> None:
    """A copy cut short (what a full disk at the destination of ``cp`` leaves) or a file lost on
    the way: the checkpoint's layout gives every file's size, checked before anything is built."""
    job = tmp_path / "job"
    shutil.copytree(checkpointed, job)
    observations = job / "replay" / "storage" / "observation.memmap"
    if damage == "truncated":
        os.truncate(observations, observations.stat().st_size // 2)
    else:
        observations.unlink()
    args = [*JOB, "logger=none", "total_frames=400", "resume=true", f"hydra.run.dir={job}"]
    result = run_without_traceback(args, tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-3000:]
    (error,) = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    why = "holds 8000 bytes, the checkpoint 16000" if damage == "truncated" else "No such file or directory"
    assert "replay" in error and "cannot be loaded" in error and why in error, error
    assert "replay/storage/observation.memmap" in error, error
