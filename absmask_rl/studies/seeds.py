"""Independent random streams for one seed of a study.

Every seed of a study is its own experiment. Its random numbers come from CPU ``torch.Generator``s
seeded from ``numpy.random.SeedSequence((seed, stream))``, never from the global RNG, so running a
seed alone or inside a batch of seeds gives the same experiment, and one stream's draws (say the
replay sampling) never shift another's (say the distractor constants).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

STREAM_IDS = {
    "weights": 0,  # initial weights (Study A) / network initialisation (Study B)
    "data": 1,  # evaluation points and sampled batches (Study A)
    "distractors": 2,  # W, b, mu of the toy MDP's distractors (Study B)
    "env": 3,  # initial states, exploration, distractor noise, replay sampling (Study B)
    "reference_eval": 4,  # the fresh distractor constants of the reference protocol (Study B)
}


def stream_seed(seed: int, stream: str) -> int:
    """The 64-bit seed of ``stream`` for experiment seed ``seed``."""
    if stream not in STREAM_IDS:
        raise ValueError(f"unknown random stream {stream!r}; known: {sorted(STREAM_IDS)}")
    state = np.random.SeedSequence((int(seed), STREAM_IDS[stream])).generate_state(2, np.uint32)
    return (int(state[0]) | (int(state[1]) << 32)) & 0x7FFF_FFFF_FFFF_FFFF


def generators(seeds: Sequence[int], stream: str) -> list[torch.Generator]:
    """One CPU generator per experiment seed for ``stream``."""
    return [torch.Generator().manual_seed(stream_seed(s, stream)) for s in seeds]
