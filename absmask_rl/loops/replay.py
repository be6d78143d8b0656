"""Uniform replay for a seed batch: one TorchRL storage, every seed sampling its own transitions.

A storage item is one env step of all K seeds (a ``[K]`` tensordict), so the storage is
``[capacity, K]`` and the seeds, stepping in lockstep, fill it together. It is memory-mapped in
the job directory (``replay/``), shared by the job's seeds, and keeps each observation once
(:class:`~absmask_rl.loops.compact_storage.CompactMemmapStorage`). Sampling is per seed:
:class:`PerSeedSampler` draws seed ``k``'s ``batch_size`` rows uniformly from the filled ones with
seed ``k``'s own generator (its ``replay`` stream), so a seed draws the same indices alone as in a
batch, and a batch is ``[K, batch_size]`` with row ``k`` from seed ``k``'s experience only.
(Hand-written sampler: TorchRL's samplers draw one index set for the whole storage.)
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from absmask_rl.loops.compact_storage import CompactMemmapStorage

# What the SAC and TD3 losses read; the rest of the collected data is not stored
# (("next", "observation") is rebuilt from the successor's observation where it equals it).
STORED_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


class PerSeedSampler(Sampler):
    """Seed ``k`` draws its rows from ``generators[k]``; indices ``(rows, seeds)``, each ``[K, B]``."""

    requires_shared_state = False

    def __init__(self, generators: Sequence[torch.Generator]) -> None:
        self.generators = list(generators)
        self._seeds = torch.arange(len(self.generators)).unsqueeze(1)

    def sample(self, storage: Storage, batch_size: int) -> tuple[tuple[torch.Tensor, torch.Tensor], dict]:
        n = len(storage)
        if n == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        rows = torch.stack([torch.randint(0, n, (batch_size,), generator=g) for g in self.generators])
        return (rows, self._seeds.expand_as(rows)), {}

    def _empty(self) -> None:
        pass

    def dumps(self, path: Any) -> None:
        pass

    def loads(self, path: Any) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"generators": [g.get_state() for g in self.generators]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        for g, s in zip(self.generators, state_dict["generators"], strict=True):
            g.set_state(s)


def make_replay_buffer(
    algo: DictConfig,
    total_frames: int,
    generators: Sequence[torch.Generator],
    directory: Path,
    fresh: bool = True,
    capacity: int | None = None,
) -> TensorDictReplayBuffer:
    """``min(buffer_size, total_frames)`` steps of every seed (or ``capacity``, a resumed run's),
    memory-mapped under ``directory`` (a TorchRL ``LazyMemmapStorage`` that keeps each observation
    once: the buffer is written to disk as it fills, so a checkpoint saves its metadata and the
    few kept next observations only); ``sample()`` gives
    ``[K, algo.batch_size]``, one generator per seed. ``fresh``: start empty (an earlier run's
    buffer in ``directory`` is deleted); otherwise a resumed run loads it."""
    directory = Path(directory)
    if fresh and directory.exists():
        shutil.rmtree(directory)
    storage = CompactMemmapStorage(
        capacity or min(algo.buffer_size, total_frames),
        keys=STORED_KEYS,
        scratch_dir=directory / "storage",
        existsok=not fresh,
    )
    return TensorDictReplayBuffer(
        storage=storage, sampler=PerSeedSampler(generators), batch_size=algo.batch_size
    )


def add_steps(buffer: TensorDictReplayBuffer, data: TensorDictBase) -> None:
    """Store collected ``data`` (``[K, T]``: seeds, then time) as T items of K seeds each."""
    buffer.extend(data.select(*STORED_KEYS).transpose(0, 1).contiguous())
