"""One experiment seed drives every random stream, each through its own child seed.

Children come from ``numpy.random.SeedSequence(seed).spawn``, so streams are independent of each
other and of how many draws another stream makes (adding an evaluation never changes training).
New streams are only ever appended: child ``i`` of a ``SeedSequence`` does not depend on how many
children are spawned, so an added stream leaves every existing one unchanged.

In a seed batch (``batch_seeds=K``) every seed draws from its own children: weights (``init``),
replay sampling (``replay``), action and target-policy smoothing noise (``exploration``; TD3's
smoothing is drawn per seed by :class:`~absmask_rl.modules.networks.SmoothingNoise`, TorchRL's
own draw there scaled to zero), envs and distractors. No training draw comes from the global generators:
they are seeded from the batch's first seed only for libraries that draw globally, and a
batch-invariance test (seed 5 in a batch against seed 5 alone) would show one that did.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, fields

import numpy as np
import torch


@dataclass(frozen=True)
class Seeds:
    """Each stream's child seed, in spawn order (child ``i`` is field ``i``): a new stream is
    appended last, which leaves every existing seed's streams unchanged."""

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
    probe: int  # the input-sensitivity probe's donor states at the end of training

    def generator(self, stream: str, device: torch.device | str = "cpu") -> torch.Generator:
        """A ``torch.Generator`` on ``device`` seeded for ``stream``."""
        return torch.Generator(device=device).manual_seed(getattr(self, stream))


def derive_seeds(seed: int) -> Seeds:
    children = np.random.SeedSequence(seed).spawn(len(fields(Seeds)))
    return Seeds(*(int(c.generate_state(1)[0]) for c in children))


def seed_everything(seeds: Seeds) -> None:
    """Seed the global RNGs, for libraries that draw from them (no training stream does)."""
    torch.manual_seed(seeds.torch)
    np.random.seed(seeds.torch % 2**32)
    random.seed(seeds.torch)
