"""Mixed precision for the networks of an update (``precision`` config key).

``bf16`` runs the updates' forward passes under ``torch.autocast`` with bfloat16: matrix products
and activations in bf16 (CPUs with AMX and recent GPUs run them several times faster), float32
master weights, optimizer states, losses and distributions (the seed-batched MLPs return float32).
``fp32`` (the default) changes nothing. Acting and evaluation always run in float32.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch

PRECISIONS = ("fp32", "bf16")


@dataclass(frozen=True)
class Precision:
    name: str = "fp32"
    device_type: str = "cpu"

    def __post_init__(self) -> None:
        if self.name not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.name!r}")

    def autocast(self) -> contextlib.AbstractContextManager:
        if self.name == "fp32":
            return contextlib.nullcontext()
        return torch.autocast(self.device_type, dtype=torch.bfloat16)
