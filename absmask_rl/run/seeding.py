"""One experiment seed drives every random stream, each through its own child seed.

Children come from ``numpy.random.SeedSequence(seed).spawn``, so streams are independent of each
other and of how many draws another stream makes (adding an evaluation never changes training).
New streams are only ever appended: child ``i`` of a ``SeedSequence`` does not depend on how many
children are spawned, so an added stream leaves every existing one unchanged.

In a seed batch (``batch_seeds=K``) every seed draws from its own children: weights (``init``),
replay sampling (``replay``), action noise (``exploration``), envs and distractors. Only what
TorchRL's losses draw internally from the global generator (TD3's target-policy smoothing noise)
comes from the global stream, seeded by the batch's first seed.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
import torch

STREAMS = (
    "torch",
    "train_env",
    "eval_env",
    "train_distractors",
    "eval_distractors",
    "train_noise",
    "eval_noise",
    "init",
    "replay",
    "exploration",
    "masker",
    "world",
)


@dataclass(frozen=True)
class Seeds:
    torch: int
    train_env: int
    eval_env: int
    train_distractors: int
    eval_distractors: int
    train_noise: int
    eval_noise: int
    init: int
    replay: int
    exploration: int
    masker: int
    world: int  # what a seed's training and evaluation envs share: a projection, recorded task inputs

    def generator(self, stream: str, device: torch.device | str = "cpu") -> torch.Generator:
        """A ``torch.Generator`` on ``device`` seeded for ``stream``."""
        return torch.Generator(device=device).manual_seed(getattr(self, stream))


def derive_seeds(seed: int) -> Seeds:
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return Seeds(**{name: int(c.generate_state(1)[0]) for name, c in zip(STREAMS, children, strict=True)})


def seed_everything(seeds: Seeds) -> None:
    """Seed the global RNGs (network init, exploration, replay sampling)."""
    torch.manual_seed(seeds.torch)
    np.random.seed(seeds.torch % 2**32)
    random.seed(seeds.torch)
