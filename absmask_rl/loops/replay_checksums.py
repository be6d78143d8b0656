"""Checksums of the replay buffer's memory-mapped files, so a corrupt buffer is found before a
resumed run trains on it.

The buffer's files are written in place as it fills (:mod:`absmask_rl.loops.compact_storage`), so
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

import zlib
from collections.abc import Iterable

import torch
from tensordict import TensorDictBase

BLOCK_ROWS = 4096


def memmap_files(storage: TensorDictBase) -> dict[str, torch.Tensor]:
    """The storage's memory-mapped leaves by their file name, relative to the storage directory."""
    out = {}
    for key, tensor in storage.items(include_nested=True, leaves_only=True):
        name = "/".join(key) if isinstance(key, tuple) else key
        out[f"{name}.memmap"] = tensor
    return dict(sorted(out.items()))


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
        self,
        files: dict[str, torch.Tensor],
        length: int,
        capacity: int,
        cursor: int,
        window: int,
        newest: int | None,
        kept: str,
    ) -> list[tuple[str, int, int]]:
        """``(file, first row, last row + 1)`` of every block whose bytes differ from the
        checkpoint's. The ``window`` rows from ``cursor`` on (mod ``capacity``), which the
        interrupted run may have written after the checkpoint, are not compared."""
        rewritable = torch.zeros(capacity, dtype=torch.bool)
        rewritable[(cursor + torch.arange(min(window, capacity))) % capacity] = True
        bad = []
        for name, tensor in files.items():
            saved = self.crcs.get(name)
            if saved is None or len(saved) < -(-length // self.block_rows):
                bad.append((name, 0, length))
                continue
            for b in range(-(-length // self.block_rows)):
                start, stop = self._block(b, length)
                if bool(rewritable[start:stop].any()):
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
