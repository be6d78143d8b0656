"""The state files' rules, one at a time, without training: a checkpoint is written through no
link, read by a reader without a change to the job, tied to its job and seed by digest; the
replay files are mapped only by their own names; the lock is never a link's target."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from absmask_rl.loops.replay import STORED_KEYS, CompactMemmapStorage, ReplayLayoutError
from absmask_rl.run import checkpoint, jobs
from absmask_rl.run.jobs import _unquoted, exists_error, job_dir_of, link_error, linked_path


def seeds_dirs(tmp_path):
    dirs = [tmp_path / "seed0", tmp_path / "seed1"]
    for d in dirs:
        d.mkdir()
    return dirs


def save(tmp_path, dirs, frame, value, job_id="j"):
    state = {"job_id": job_id, "frame": frame, "seeds": [0, 1]}
    checkpoint.write(tmp_path, dirs, state, [{"w": torch.full((1,), value)} for _ in dirs])


def test_a_checkpoint_removes_a_dangling_partial_link_and_never_writes_through_it(tmp_path):
    dirs = seeds_dirs(tmp_path)
    target = tmp_path / "outside.pt"
    (dirs[1] / "checkpoint.pt.partial").symlink_to(target)
    save(tmp_path, dirs, 100, 1.0)
    assert not target.exists() and not (dirs[1] / "checkpoint.pt").is_symlink()
    (dirs[0] / "checkpoint.pt.partial").symlink_to(target)
    checkpoint.load(tmp_path, dirs)  # the resume's cleanup: the link goes, its target never appears
    assert not (dirs[0] / "checkpoint.pt.partial").is_symlink() and not target.exists()


def test_a_linked_state_file_is_refused_not_followed(tmp_path):
    dirs = seeds_dirs(tmp_path)
    save(tmp_path, dirs, 100, 1.0)
    real = tmp_path / "elsewhere.pt"
    (dirs[0] / "checkpoint.pt").rename(real)
    (dirs[0] / "checkpoint.pt").symlink_to(real)
    with pytest.raises(checkpoint.CheckpointError, match="is a symbolic link"):
        checkpoint.load(tmp_path, dirs)


def test_a_reader_sees_the_committed_state_of_an_interrupted_commit_and_changes_nothing(tmp_path):
    dirs = seeds_dirs(tmp_path)
    save(tmp_path, dirs, 100, 1.0)
    old = (dirs[1] / "checkpoint.pt").read_bytes()
    save(tmp_path, dirs, 200, 2.0)
    (dirs[1] / "checkpoint.pt").rename(dirs[1] / "checkpoint.pt.partial")  # before seed 1's rename
    (dirs[1] / "checkpoint.pt").write_bytes(old)
    (tmp_path / "job_state.pt.partial").write_bytes(b"a commit never made")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    state, seeds = checkpoint.load(tmp_path, dirs, writable=False)
    assert state["frame"] == 200 and [s["w"].item() for s in seeds] == [2.0, 2.0]
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    assert (dirs[1] / "checkpoint.pt").read_bytes() == old
    checkpoint.load(tmp_path, dirs)  # the trainer's own load finishes the commit
    assert (
        not (dirs[1] / "checkpoint.pt.partial").exists() and not (tmp_path / "job_state.pt.partial").exists()
    )


def test_each_seed_file_is_tied_to_its_job_seed_and_frame(tmp_path):
    dirs = seeds_dirs(tmp_path)
    save(tmp_path, dirs, 100, 1.0)
    a, b = dirs[0] / "checkpoint.pt", dirs[1] / "checkpoint.pt"
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    with pytest.raises(
        checkpoint.CheckpointError, match="seed0/checkpoint.pt is seed 1's checkpoint, not seed 0's"
    ):
        checkpoint.load(tmp_path, dirs)
    other = tmp_path / "other"
    other_dirs = seeds_dirs(other.mkdir() or other)
    save(other, other_dirs, 100, 1.0, job_id="k")
    a.write_bytes((other_dirs[0] / "checkpoint.pt").read_bytes())
    b.write_bytes(data_b)
    with pytest.raises(checkpoint.CheckpointError, match="belongs to another job"):
        checkpoint.load(tmp_path, dirs)


def test_a_pickle_in_a_state_file_is_one_line(tmp_path):
    class Planted:
        def __reduce__(self):
            return (print, ("ran",))

    (tmp_path / "job_state.pt").write_bytes(
        checkpoint._serialized({"schema_version": checkpoint.SCHEMA_VERSION, "x": Planted()})
    )
    with pytest.raises(checkpoint.CheckpointError) as e:
        checkpoint.load(tmp_path, [tmp_path])
    assert "holds pickled objects" in str(e.value) and "\n" not in str(e.value)


def written_storage(tmp_path):
    storage = CompactMemmapStorage(8, keys=STORED_KEYS, scratch_dir=tmp_path / "replay" / "storage")
    step = TensorDict(
        {
            "observation": torch.randn(3, 2, 4),
            "action": torch.randn(3, 2, 1),
            "next": {
                "observation": torch.randn(3, 2, 4),
                "reward": torch.randn(3, 2, 1),
                "done": torch.zeros(3, 2, 1, dtype=torch.bool),
                "terminated": torch.zeros(3, 2, 1, dtype=torch.bool),
                "truncated": torch.zeros(3, 2, 1, dtype=torch.bool),
            },
        },
        batch_size=[3, 2],
    )
    storage.set(torch.arange(3), step)
    storage._len = 3
    return storage


def test_the_replay_files_are_mapped_again_from_their_layout(tmp_path):
    storage = written_storage(tmp_path)
    layout, before = storage.layout(), storage._storage["observation"][:3].clone()
    again = CompactMemmapStorage(
        8, keys=STORED_KEYS, scratch_dir=tmp_path / "replay" / "storage", existsok=True
    )
    again.map_files(layout, 3)
    assert len(again) == 3 and torch.equal(again._storage["observation"][:3], before)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda lay: lay.update({"../../x.memmap": lay.pop("action.memmap")}), "describes replay files"),
        (lambda lay: lay["action.memmap"].update(dtype="object"), "not a dtype and a shape"),
        (lambda lay: lay["action.memmap"].update(shape=[9, 2, 1]), "is not \\[8, K, ...\\]"),
    ],
)
def test_a_layout_that_is_not_the_storages_own_is_refused(tmp_path, change, message):
    layout = written_storage(tmp_path).layout()
    change(layout)
    again = CompactMemmapStorage(
        8, keys=STORED_KEYS, scratch_dir=tmp_path / "replay" / "storage", existsok=True
    )
    with pytest.raises(ReplayLayoutError, match=message):
        again.map_files(layout, 3)


def test_a_replay_file_that_is_a_link_or_cut_is_refused(tmp_path):
    layout = written_storage(tmp_path).layout()
    action = tmp_path / "replay" / "storage" / "action.memmap"
    real = tmp_path / "action.memmap"
    action.rename(real)
    action.symlink_to(real)
    again = CompactMemmapStorage(
        8, keys=STORED_KEYS, scratch_dir=tmp_path / "replay" / "storage", existsok=True
    )
    with pytest.raises(ReplayLayoutError, match="action.memmap is a symbolic link"):
        again.map_files(layout, 3)
    action.unlink()
    action.write_bytes(real.read_bytes()[:-4])
    with pytest.raises(ReplayLayoutError, match="bytes, the checkpoint"):
        again.map_files(layout, 3)


def test_the_lock_is_never_taken_through_a_link(tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep me")
    job = tmp_path / "job"
    job.mkdir()
    (job / "trainer.lock").symlink_to(target)
    with pytest.raises(jobs.JobLockedError, match="is a symbolic link"):
        with jobs.hold(job):
            pass
    assert target.read_text() == "keep me"


def test_links_in_a_job_directory_are_found_and_quoted_dirs_mean_one_directory(tmp_path):
    job = tmp_path / "a b"
    (job / "seed0").mkdir(parents=True)
    assert linked_path(job) is None and link_error(job) is None
    (job / "seed0" / "summary.json").symlink_to(tmp_path / "nowhere")
    assert linked_path(job) == job / "seed0" / "summary.json"
    assert "is a symbolic link" in link_error(job)
    (job / "config.yaml").write_text("seed: 0\n")
    for given in (f'"{job}"', f"'{job}'", str(job)):
        assert _unquoted(given) == str(job)
        assert job_dir_of([f"hydra.run.dir={given}"]) == job
        assert "holds a job already" in exists_error([f"hydra.run.dir={given}"])
    assert exists_error([f"hydra.run.dir={job}", "resume=true"]) is None
    assert exists_error([f"hydra.run.dir={job}", "overwrite=true"]) is None


def test_wandb_links_are_passed_over_where_the_logger_writes_and_nowhere_else(tmp_path):
    """wandb links ``latest-run``, ``debug.log`` and its core log (outside) in its folder of each
    run directory: the job's own and each ``seed<s>/`` of a seed batch."""
    job = tmp_path / "job"
    for run_dir in (job, job / "seed0", job / "seed12"):
        own = run_dir / "wandb"
        (own / "offline-run-1" / "logs").mkdir(parents=True)
        (own / "latest-run").symlink_to("offline-run-1")
        (own / "offline-run-1" / "logs" / "debug-core.log").symlink_to(tmp_path / "cache.log")
    assert linked_path(job) is None
    for elsewhere in (job / "seed0" / "replay" / "wandb", job / "other" / "wandb"):
        elsewhere.mkdir(parents=True)
        (elsewhere / "latest-run").symlink_to(tmp_path)
        assert linked_path(job) == elsewhere / "latest-run"
        (elsewhere / "latest-run").unlink()
    (job / "seed0" / "wandb").rename(job / "seed0" / "wandb.bak")
    assert linked_path(job) == job / "seed0" / "wandb.bak" / "latest-run"


def test_the_rows_ahead_of_a_wrapped_ring_survive_a_checkpoint_and_are_put_back(tmp_path):
    storage = written_storage(tmp_path)  # 3 of 8 rows written, the cursor at row 3
    assert storage.rows_ahead(4) is None  # rows 3-6 hold nothing yet: nothing to keep
    assert storage.rows_ahead(7)["rows"].tolist() == [0, 1]  # rows 3-7, then 0-1: the window wraps
    storage._len = storage.max_size  # as a wrapped ring
    ahead = storage.rows_ahead(4)
    assert ahead["rows"].tolist() == [3, 4, 5, 6]
    loaded = checkpoint._parse(
        tmp_path / "x", checkpoint._serialized({"schema_version": checkpoint.SCHEMA_VERSION, "ahead": ahead})
    )["ahead"]
    before = storage._storage["observation"].clone()
    storage._storage["observation"][3:7] = 7.0  # what a crashed run after the checkpoint wrote
    storage.put_back(loaded)
    assert torch.equal(storage._storage["observation"], before)
    loaded["rows"] = torch.tensor([9])
    with pytest.raises(ReplayLayoutError, match="rows outside"):
        storage.put_back(loaded)
