"""Uniform replay for a seed batch: one TorchRL storage, every seed sampling its own transitions.

A storage item is one env step of all K seeds (a ``[K]`` tensordict), so the storage is
``[capacity, K]`` and the seeds, stepping in lockstep, fill it together. It is memory-mapped in
the job directory (``replay/``), shared by the job's seeds, and keeps each observation once
(:class:`~absmask_rl.loops.replay.CompactMemmapStorage`). Sampling is per seed:
:class:`PerSeedSampler` draws seed ``k``'s ``batch_size`` rows uniformly from the filled ones with
seed ``k``'s own generator (its ``replay`` stream), so a seed draws the same indices alone as in a
batch, and a batch is ``[K, batch_size]`` with row ``k`` from seed ``k``'s experience only.
(Hand-written sampler: TorchRL's samplers draw one index set for the whole storage.)

A memory-mapped replay storage that keeps each observation once.

Why: a transition's ``("next", "observation")`` is, bit for bit, the ``observation`` of the step
written right after it, except where an episode ended (the collector then resets the env: the
next step starts from the reset observation, and the final observation, which a truncated
episode's target must bootstrap from, exists nowhere else), at the newest row (whose successor
is not written yet) and where a resumed run's collector started over. Storing both observations
doubled the buffer (about 0.5 KB per transition per seed on cheetah-run with 20 + 20
distractors). This storage writes ``observation`` and the rest of each transition to TorchRL's
``LazyMemmapStorage`` and keeps a next observation itself only where it differs from the
successor's observation (compared bit for bit when the successor is written), in a small
in-memory table that checkpoints carry; sampling rebuilds ``("next", "observation")``, so a
sampled batch is identical to the one a storage of both observations gives. The storage index
that TorchRL's writer adds to every item (8 bytes per transition and seed) is not stored either:
``TensorDictReplayBuffer.sample`` sets a batch's ``"index"`` from the sampler.

Hand-written because TorchRL's compact path (``Collector(compact_obs=True)`` with the
``NextStateReconstructor`` replay transform) rebuilds next observations only inside sampled
slices and writes ``NaN`` at episode ends, which uniform transition sampling and bootstrapping
from a truncated episode's final observation cannot use.

Layout as in :mod:`absmask_rl.loops.replay`: an item is one env step of all K seeds, the storage
``[capacity, K]``; a sample is indexed by ``(rows, seeds)``.

Checksums of the replay buffer's memory-mapped files, so a corrupt buffer is found before a
resumed run trains on it.

The buffer's files are written in place as it fills (:mod:`absmask_rl.loops.replay`), so
nothing else notices bytes that changed on disk between a checkpoint and its resume (a bad
block, a stray write, a truncated copy). The rows are split into blocks of ``block_rows``; a
CRC-32 (``zlib``, hand-written bookkeeping because TorchRL's storages keep no checksums) of every
block of every file is kept, and a checkpoint recomputes only the blocks written since the last
one, so its cost is per new row, not per buffer. A resume recomputes them all and compares.

What is compared is what the checkpoint committed: rows ``[0, len)``, except what a run may
rewrite after a checkpoint without anything being wrong, which a crash then leaves on disk: the
"kept" flag of the newest row (set when its successor arrives) and the blocks that the rows after
the write cursor fall in, up to the rows a run writes between two checkpoints (an interrupted run
wrote them; they are only compared where the ring cannot have reached, which is every block but
one or two).
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import MemoryMappedTensor, TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import Storage

from absmask_rl import compat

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


class PerSeedSampler(compat.PlainSampler):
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
    buffer.extend(data.select(*STORED_KEYS).transpose(0, 1))  # views: the storage copies them


OBSERVATION = "observation"
NEXT_OBSERVATION = ("next", "observation")
KEPT = "next_observation_kept"  # [capacity, K] bool: the next observation is in the table
DTYPES = {
    str(d).removeprefix("torch."): d
    for d in (
        torch.float16,
        torch.bfloat16,
        torch.float32,
        torch.float64,
        torch.bool,
        torch.uint8,
        torch.int32,
        torch.int64,
    )
}


class ReplayLayoutError(ValueError):
    """A replay directory, or a checkpoint's description of it, that is not this storage's."""


def _bits(x: Tensor) -> Tensor:
    """``x`` as integers of the same width, so equality is bit equality (``-0.0 != 0.0``, NaN == NaN)."""
    return x.view({1: torch.uint8, 2: torch.int16, 4: torch.int32, 8: torch.int64}[x.element_size()])


class CompactMemmapStorage(compat.InitHookStorage):
    """``LazyMemmapStorage`` of transitions without ``("next", "observation")``, which
    :meth:`get` rebuilds from the successor row or the kept table (see the module docstring).
    Written by a round-robin writer (consecutive rows, wrapping around); :meth:`kept_state` and
    :meth:`load_kept_state` are the table's part of a checkpoint."""

    def __init__(self, max_size: int, keys: Sequence[str | tuple[str, ...]] = (), **kwargs: Any) -> None:
        super().__init__(max_size, **kwargs)
        self.file_names = file_names(keys)
        self._kept: dict[int, Tensor] = {}  # row -> [K, obs_dim]
        self._newest: int | None = None
        self.checksums = ReplayChecksums()
        self._leaves_of: TensorDictBase | None = None
        self._plain: dict[str | tuple[str, ...], Tensor] = {}
        self._rows_of: dict[str | tuple[str, ...], Tensor] = {}

    @property
    def files(self) -> dict[str, Tensor]:
        """The memory-mapped tensors by their file name, relative to the storage directory."""
        leaves = compat.storage_tensors(self).items(include_nested=True, leaves_only=True)
        return dict(sorted((file_name(k), t) for k, t in leaves))

    def reserve(self) -> None:
        """Allocate every memory-mapped file's blocks on disk now. TorchRL creates them sparse, so
        a full disk would otherwise surface hours later as a ``SIGBUS`` on the page fault of a
        write into the mapping (what happens on a full ``tmpfs`` here), killing the process
        without a word; reserved, it is an ``ENOSPC`` ``OSError`` at the first write, naming the
        file and the bytes the whole buffer needs."""
        files = self.files
        needed = sum(t.numel() * t.element_size() for t in files.values())
        for tensor in files.values():
            fd = os.open(tensor.filename, os.O_RDWR)
            try:
                os.posix_fallocate(fd, 0, tensor.numel() * tensor.element_size())
            except OSError as e:
                if e.errno not in (errno.ENOSPC, errno.EDQUOT):
                    raise
                error = OSError(e.errno, f"{os.strerror(e.errno)}: the replay buffer needs {needed} bytes")
                error.filename, error.needed = tensor.filename, needed
                raise error from e
            finally:
                os.close(fd)

    on_init = reserve  # once the storage's files exist

    def layout(self) -> dict[str, dict] | None:
        """Each memory-mapped file's name, dtype and shape (``None`` before the first write): what
        a resume maps again, in a checkpoint, as plain strings and integers."""
        if not self.initialized:
            return None
        return {
            name: {"dtype": str(t.dtype).removeprefix("torch."), "shape": list(t.shape)}
            for name, t in self.files.items()
        }

    def sync(self) -> list[str]:
        """The memory-mapped files' paths, for a checkpoint to ``fsync`` (their dirty pages)."""
        if not self.initialized:
            return []
        return [t.filename for t in self.files.values()]

    def map_files(self, layout: dict[str, dict], length: int) -> None:
        """Map the files that a checkpoint's ``layout`` describes, as they are on disk, and take
        ``length`` rows as filled. This replaces TorchRL's ``loads``, which unpickles the
        directory's prefetch state and reads its JSON metadata with pickling allowed: a job
        directory is data, and nothing in it is unpickled or names what is opened
        (:func:`checked_layout` says what a layout may be)."""
        entries = checked_layout(layout, self.scratch_dir, self.max_size, self.file_names)
        storage = TensorDict({}, batch_size=next(iter(entries.values()))[1][:2])
        for name, (dtype, shape) in entries.items():
            key = tuple(name.removesuffix(".memmap").split("/"))
            path = Path(self.scratch_dir) / name
            try:  # shared, never copy-on-write: the rows a resumed run writes must reach the file
                tensor = MemoryMappedTensor.from_filename(path, dtype, shape, mode="r+")
            except PermissionError as e:
                raise PermissionError(errno.EACCES, "Permission denied", str(path)) from e
            storage.set(key if len(key) > 1 else key[0], tensor)
        compat.set_storage(self, storage, length)

    def checksum_state(self) -> dict:
        """The checksums of every block of rows, recomputed where written since the last call
        (:class:`~absmask_rl.loops.replay.ReplayChecksums`); a checkpoint keeps them."""
        if not self.initialized:
            return self.checksums.state_dict()
        return self.checksums.update(self.files, len(self), self._newest, f"{KEPT}.memmap")

    def rows_ahead(self, window: int) -> dict | None:
        """Of the ``window`` rows after the write cursor, those that hold transitions (the ring
        has wrapped, or will within the window), of every file; ``None`` where there are none.
        A run after this checkpoint overwrites them first; the checkpoint keeps them, so that a
        resume after a crash puts them back (:meth:`put_back`) and samples what the stopped run
        sampled. Rows past the length are never sampled before they are written again."""
        if not self.initialized or window <= 0:
            return None
        rows = self._ahead(window)
        rows = rows[rows < len(self)]
        if rows.numel() == 0:
            return None
        return {"rows": rows, "files": {n: t[rows] for n, t in self.files.items()}}  # copies

    def _ahead(self, window: int) -> Tensor:
        """The ``window`` rows from the write cursor on (mod the capacity): what a run writes next."""
        cursor = 0 if self._newest is None else (self._newest + 1) % self.max_size
        return (cursor + torch.arange(min(window, self.max_size))) % self.max_size

    def put_back(self, saved: dict) -> None:
        """Write a checkpoint's :meth:`rows_ahead` back into the files (what a crashed run after
        it overwrote); its rows and shapes must be this storage's, else a
        :class:`ReplayLayoutError`."""
        files, rows = self.files, saved["rows"]
        if sorted(saved["files"]) != sorted(files):
            raise ReplayLayoutError(
                f"the checkpoint keeps rows of {sorted(saved['files'])}, not {sorted(files)}"
            )
        if rows.dtype != torch.int64 or rows.ndim != 1 or bool(((rows < 0) | (rows >= self.max_size)).any()):
            raise ReplayLayoutError(f"the checkpoint keeps rows outside [0, {self.max_size})")
        for name, tensor in files.items():
            values = saved["files"][name]
            if values.shape != (len(rows), *tensor.shape[1:]) or values.dtype != tensor.dtype:
                raise ReplayLayoutError(f"the checkpoint keeps rows of {name} as {list(values.shape)}")
            tensor[rows] = values

    def verify_checksums(self, window: int) -> list[tuple[str, int, int]]:
        """``(file path, first row, last row + 1)`` of the blocks whose bytes differ from the loaded
        checksums (the ``window`` rows after the write cursor are not compared)."""
        if not self.initialized or len(self) == 0:
            return []
        files = self.files
        bad = self.checksums.verify(files, len(self), self._ahead(window), self._newest, f"{KEPT}.memmap")

        def path(name: str) -> str:
            return files[name].filename if name in files else os.path.join(self.scratch_dir, name)

        return [(path(name), start, stop) for name, start, stop in bad]

    def set(self, cursor: Any, data: TensorDictBase, *, set_cursor: bool = True) -> None:
        rows = torch.as_tensor(cursor).reshape(-1).tolist()
        obs, next_obs = data.get(OBSERVATION), data.get(NEXT_OBSERVATION)
        self.checksums.mark(rows)
        for row in rows:  # rows overwritten by the ring lose their kept observations
            self._kept.pop(row, None)
        differs = torch.ones(next_obs.shape[:-1], dtype=torch.bool)  # [T, K]; the newest: kept
        steps = [len(rows) - 1]  # those whose next observation the table keeps
        if len(rows) > 1:  # one step a write (frames_per_batch=1): nothing to compare
            differs[:-1] = (_bits(next_obs[:-1]) != _bits(obs[1:])).any(-1)
            steps = [*differs[:-1].any(-1).nonzero().flatten().tolist(), *steps]
        compact = data.exclude(NEXT_OBSERVATION, "index")  # sampling sets the index itself
        compact.set(KEPT, differs)
        super().set(cursor, compact, set_cursor=set_cursor)
        previous = self._newest
        if previous is not None and previous not in rows and previous in self._kept:
            still = (_bits(self._kept[previous]) != _bits(obs[0])).any(-1)  # its successor arrived
            self._leaves()[KEPT][previous] = still
            self.checksums.mark([previous])
            if not bool(still.any()):
                del self._kept[previous]
        for t in steps:
            self._kept[rows[t]] = next_obs[t].clone()
        self._newest = rows[-1]

    def _leaves(self) -> dict[str | tuple[str, ...], Tensor]:
        """The stored tensors as plain tensors on the same memory, by key: indexing a
        ``MemoryMappedTensor`` wraps each result in Python (its file name parsed again), about
        15 us a leaf; a plain view of its memory indexes as any tensor. Rebuilt whenever the
        storage's tensors are replaced (its first write, a resume's mapping), with
        :attr:`_rows_of`, the same views flattened to one row per ``(row, seed)``."""
        tensors = compat.storage_tensors(self)
        if self._leaves_of is not tensors:
            items = tensors.items(include_nested=True, leaves_only=True)
            self._plain = {key: t.as_subclass(Tensor) for key, t in items}
            self._rows_of = {key: t.view(-1, *t.shape[2:]) for key, t in self._plain.items()}
            self._leaves_of = tensors
        return self._plain

    def _gather(self, key: str | tuple[str, ...], flat: Tensor, shape: torch.Size) -> Tensor:
        """The stored ``key`` at the flat indices ``row * K + seed``, as ``[*shape, ...]``: one
        ``index_select`` of whole rows, 2-3x faster than indexing ``[rows, seeds]`` (the same
        values, copied)."""
        rows = self._rows_of[key]
        return rows.index_select(0, flat).view(*shape, *rows.shape[1:])

    def get(self, index: Any) -> TensorDictBase:
        """``index``: ``(rows, seeds)``, each ``[K, B]`` (rows below the length: the sampler's);
        any other index is TorchRL's."""
        if not (isinstance(index, tuple) and len(index) == 2 and self.initialized):
            return super().get(index)
        rows, seeds = index
        leaves, k = self._leaves(), self._plain[KEPT].shape[1]
        flat = (rows * k + seeds).reshape(-1)
        out = TensorDict(
            {key: self._gather(key, flat, rows.shape) for key in leaves},
            batch_size=rows.shape,
            device=self.device,
        )
        kept = out.pop(KEPT)
        successor = torch.where(kept, rows, (rows + 1) % self.max_size)
        next_obs = self._gather(OBSERVATION, (successor * k + seeds).reshape(-1), rows.shape)
        if bool(kept.any()):
            at = kept.nonzero(as_tuple=True)
            next_obs[at] = torch.stack(
                [self._kept[r][s] for r, s in zip(rows[at].tolist(), seeds[at].tolist(), strict=True)]
            )
        out.set(NEXT_OBSERVATION, next_obs)
        return out

    def kept_bytes(self) -> int:
        return sum(t.numel() * t.element_size() for t in self._kept.values())

    def kept_state(self) -> dict:
        rows = sorted(self._kept)
        return {
            "rows": torch.tensor(rows, dtype=torch.long),
            "observations": torch.stack([self._kept[r] for r in rows]) if rows else torch.empty(0),
            "newest": self._newest,
        }

    def load_kept_state(self, state: dict) -> None:
        """The table as a checkpoint saved it. Flags that the memory-mapped files hold from writes
        after that checkpoint are rewritten by the resumed run's first write, before it samples."""
        self._kept = {int(r): o.clone() for r, o in zip(state["rows"], state["observations"], strict=True)}
        self._newest = state["newest"]


def file_name(key: str | tuple[str, ...]) -> str:
    """The memory-mapped file of a stored key, relative to the storage directory."""
    return f"{'/'.join(key) if isinstance(key, tuple) else key}.memmap"


def file_names(keys: Sequence[str | tuple[str, ...]]) -> list[str]:
    """The storage's own files for the stored ``keys``: every key but the next observation, and
    the kept flags."""
    names = [k for k in keys if k != NEXT_OBSERVATION] + [KEPT]
    return sorted(map(file_name, names))


def checked_layout(
    layout: dict[str, dict], directory: str | Path, capacity: int, names: Sequence[str]
) -> dict[str, tuple[torch.dtype, list[int]]]:
    """``name -> (dtype, shape)`` of a checkpoint's replay layout, once every rule holds: each name
    one of the storage's own ``names``, each dtype one of :data:`DTYPES`, each shape
    ``[capacity, K, ...]``, each file under ``directory`` a regular file (no link, nor a link on
    the way to it) of exactly the bytes its dtype and shape need; else a
    :class:`ReplayLayoutError` naming what breaks one."""
    root = Path(directory)
    if sorted(layout) != list(names):
        raise ReplayLayoutError(
            f"the checkpoint describes replay files {sorted(layout)}; this storage has {list(names)}"
        )
    out, batch = {}, None
    for name in names:
        entry = layout[name]
        dtype, shape = DTYPES.get(str(entry.get("dtype"))), entry.get("shape")
        if (
            dtype is None
            or not isinstance(shape, list)
            or not all(isinstance(n, int) and n >= 0 for n in shape)
        ):
            raise ReplayLayoutError(
                f"the checkpoint's entry for {name} is not a dtype and a shape: {entry!r}"
            )
        if len(shape) < 2 or shape[0] != capacity or (batch is not None and shape[:2] != batch):
            raise ReplayLayoutError(f"{name}: shape {shape} is not [{capacity}, K, ...]")
        batch = shape[:2]
        path, part = root / name, root.parent
        for piece in ("", root.name, *name.split("/")):
            part = part / piece if piece else part
            mode = os.lstat(part).st_mode  # FileNotFoundError: a file gone
            if stat.S_ISLNK(mode):
                raise ReplayLayoutError(f"{part} is a symbolic link; a job directory holds plain files only")
        if not stat.S_ISREG(mode):
            raise ReplayLayoutError(f"{path} is not a regular file")
        needed = int(torch.Size(shape).numel()) * torch.empty((), dtype=dtype).element_size()
        if os.lstat(path).st_size != needed:
            raise ReplayLayoutError(f"{path} holds {os.lstat(path).st_size} bytes, the checkpoint {needed}")
        out[name] = (dtype, shape)
    return out


BLOCK_ROWS = 4096


def _crc(tensor: torch.Tensor, start: int, stop: int, skip_row: int | None = None) -> int:
    rows = tensor[start:stop]
    if skip_row is not None and start <= skip_row < stop:
        rows = rows.clone()
        rows[skip_row - start] = 0
    return zlib.crc32(rows.contiguous().view(torch.uint8).numpy())


class ReplayChecksums:
    """Per file, the CRC-32 of every block of rows; :meth:`mark` the rows a write touches,
    :meth:`update` before a checkpoint, :meth:`verify` after loading one."""

    def __init__(self, block_rows: int = BLOCK_ROWS) -> None:
        self.block_rows = block_rows
        self.crcs: dict[str, list[int]] = {}
        self.dirty: set[int] = set()

    def mark(self, rows: Iterable[int]) -> None:
        self.dirty.update(r // self.block_rows for r in rows)

    def _block(self, b: int, length: int) -> tuple[int, int]:
        return b * self.block_rows, min((b + 1) * self.block_rows, length)

    def update(self, files: dict[str, torch.Tensor], length: int, newest: int | None, kept: str) -> dict:
        """Recompute the blocks written since the last call; returns the checkpoint's part."""
        n_blocks = -(-length // self.block_rows)
        for name, tensor in files.items():
            crcs = self.crcs.setdefault(name, [])
            crcs.extend([0] * (n_blocks - len(crcs)))
            for b in sorted(self.dirty):
                if b < n_blocks:
                    crcs[b] = _crc(tensor, *self._block(b, length), newest if name == kept else None)
        self.dirty.clear()
        return self.state_dict()

    def verify(
        self, files: dict[str, torch.Tensor], length: int, rewritable: Tensor, newest: int | None, kept: str
    ) -> list[tuple[str, int, int]]:
        """``(file, first row, last row + 1)`` of every block whose bytes differ from the
        checkpoint's. A block holding one of the ``rewritable`` rows, which the interrupted run may
        have written after the checkpoint, is not compared."""
        bad = []
        for name, tensor in files.items():
            saved = self.crcs.get(name)
            if saved is None or len(saved) < -(-length // self.block_rows):
                bad.append((name, 0, length))
                continue
            for b in range(-(-length // self.block_rows)):
                start, stop = self._block(b, length)
                if bool(((rewritable >= start) & (rewritable < stop)).any()):
                    continue
                if _crc(tensor, start, stop, newest if name == kept else None) != saved[b]:
                    bad.append((name, start, stop))
        # TorchRL loads a storage without the leaves whose files are gone, not a word said
        bad += [(name, 0, length) for name in sorted(self.crcs.keys() - files.keys())]
        return bad

    def state_dict(self) -> dict:
        return {
            "block_rows": self.block_rows,
            "crcs": {name: torch.tensor(c, dtype=torch.int64) for name, c in self.crcs.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        self.block_rows = int(state["block_rows"])
        self.crcs = {name: t.tolist() for name, t in state["crcs"].items()}
        self.dirty.clear()
