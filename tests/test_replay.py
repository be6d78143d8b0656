"""The compact replay storage: every transition it gives back equals what a storage of both
observations gives (episode ends, the newest row and a wrapped ring included), at under 60 % of
the bytes, and its checkpoint state continues exactly. Real reacher-hard rollouts with 20 + 20
distractors, two seeds, episodes of 1000 steps."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.data import LazyMemmapStorage, TensorDictReplayBuffer

from absmask_rl.loops.replay import (
    STORED_KEYS,
    CompactMemmapStorage,
    PerSeedSampler,
    add_steps,
    make_replay_buffer,
)
from tests.algos.agents import reacher_env


@pytest.fixture(scope="module")
def steps() -> torch.Tensor:
    """2,300 steps of each of two seeds (``[K, T]``): two episode ends, at steps 999 and 1999."""
    env = reacher_env([0, 1], n_con=20, n_unc=20)
    torch.manual_seed(0)
    data = env.rollout(2300, break_when_any_done=False)
    assert data["next", "done"].squeeze(-1).nonzero()[:, 1].unique().tolist() == [999, 1999]
    return data.select(*STORED_KEYS)


def both(tmp_path: Path, capacity: int) -> tuple[TensorDictReplayBuffer, TensorDictReplayBuffer]:
    """Today's compact buffer and a plain ``LazyMemmapStorage`` of both observations, with the
    same per-seed sampler state."""
    algo = OmegaConf.create({"buffer_size": capacity, "batch_size": 512})
    compact = make_replay_buffer(
        algo, capacity, [torch.Generator().manual_seed(s) for s in (0, 1)], tmp_path / "c"
    )
    plain = TensorDictReplayBuffer(
        storage=LazyMemmapStorage(capacity, scratch_dir=tmp_path / "p"),
        sampler=PerSeedSampler([torch.Generator().manual_seed(s) for s in (0, 1)]),
        batch_size=512,
    )
    return compact, plain


def every_transition(buffer: TensorDictReplayBuffer):
    n, k = len(buffer), 2
    rows = torch.arange(n).repeat(k, 1)
    seeds = torch.arange(k).unsqueeze(1).expand(k, n)
    return buffer.storage.get((rows, seeds))


def fill(buffers, data, chunks) -> None:
    start = 0
    for size in chunks:
        for b in buffers:
            add_steps(b, data[:, start : start + size])
        start += size


@pytest.mark.parametrize(("capacity", "chunks"), [(3000, [1] * 1100 + [7] * 100 + [500]), (1600, [1, 2299])])
def test_every_transition_and_every_sample_equal_a_storage_of_both_observations(
    tmp_path, steps, capacity, chunks
):
    compact, plain = both(tmp_path, capacity)
    # One step per write across the first episode's end (the default frames_per_batch=1), then
    # larger writes; 1600: the ring wraps past the first episode's end.
    fill([compact, plain], steps, chunks)
    assert isinstance(compact.storage, CompactMemmapStorage) and len(compact) == len(plain)
    a, b = every_transition(compact), every_transition(plain).exclude("index")  # set by sample()
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key
    for _ in range(5):
        x, y = compact.sample(), plain.sample()
        assert set(x.keys(True, True)) == set(y.keys(True, True))
        for key in y.keys(True, True):
            assert torch.equal(x[key], y[key]), key


def test_a_truncated_episode_keeps_its_final_observation(tmp_path, steps):
    compact, _ = both(tmp_path, 3000)
    add_steps(compact, steps)
    end = every_transition(compact)[:, 999]
    assert end["next", "truncated"].all()
    assert torch.equal(end["next", "observation"], steps[:, 999]["next", "observation"])
    assert not torch.equal(end["next", "observation"], steps[:, 1000]["observation"])  # the reset's


def test_bytes_per_stored_transition_are_at_most_60_percent_of_both_observations(tmp_path, steps):
    compact, plain = both(tmp_path, 2300)
    fill([compact, plain], steps, [2300])

    def disk_bytes(root: Path) -> int:
        return sum(p.stat().st_size for p in root.rglob("*.memmap"))

    compact_bytes = disk_bytes(tmp_path / "c") + compact.storage.kept_bytes()
    ratio = compact_bytes / disk_bytes(tmp_path / "p")
    assert ratio <= 0.6, ratio


def test_the_kept_table_of_a_checkpoint_continues_exactly_mid_episode(tmp_path, steps):
    """A checkpoint at step 1500, mid second episode (the newest row's next observation is kept);
    the lost process wrote 100 more steps to the memory-mapped files; the resumed run continues
    from a fresh episode (as it does after a mid-episode checkpoint). The buffer reopened from the
    directory and the checkpoint equals one that saw exactly the checkpointed steps and then the
    resumed ones."""
    algo = OmegaConf.create({"buffer_size": 3000, "batch_size": 512})
    generators = [torch.Generator().manual_seed(s) for s in (0, 1)]
    lost = make_replay_buffer(algo, 3000, generators, tmp_path / "job")
    add_steps(lost, steps[:, :1500])
    lost.dumps(tmp_path / "job")  # what a checkpoint writes, with the job state's part:
    length, writer, kept = len(lost), lost.writer.state_dict(), lost.storage.kept_state()
    add_steps(lost, steps[:, 1500:1600])
    resumed = make_replay_buffer(algo, 3000, generators, tmp_path / "job", fresh=False, capacity=3000)
    resumed.loads(tmp_path / "job")
    resumed.storage._len = length  # as checkpoint.restore does
    resumed.storage.load_kept_state(kept)
    resumed.writer.load_state_dict(writer)
    after = steps[:, 1000:1400]  # from a reset observation on
    add_steps(resumed, after)
    _, reference = both(tmp_path, 3000)
    add_steps(reference, steps[:, :1500])
    add_steps(reference, after)
    a, b = every_transition(resumed), every_transition(reference)
    assert len(resumed) == 1900
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key
