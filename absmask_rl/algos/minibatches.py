"""PPO's minibatches for a seed batch: each seed's own rollout, permuted by its own generator.

Hand-written because TorchRL's ``SamplerWithoutReplacement`` draws one permutation of the whole
storage: over a ``[K, T]`` rollout it would mix the seeds in each minibatch and give every seed
the same order. Here minibatch ``i`` is ``[K, T / n]``: for every seed ``k`` the ``i``-th slice of
a permutation of its ``T`` steps drawn from its generator, so seed ``k``'s minibatches are the
same alone or in any batch.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase


class SeedMinibatches:
    """``epoch(rollout)`` yields ``num_minibatches`` minibatches of every seed, without replacement."""

    def __init__(self, generators: Sequence[torch.Generator], num_minibatches: int) -> None:
        self.generators = list(generators)
        self.num_minibatches = num_minibatches

    def epoch(self, rollout: TensorDictBase) -> Iterator[TensorDictBase]:
        k, t = rollout.shape
        if k != len(self.generators):
            raise ValueError(
                f"a rollout of {len(self.generators)} seeds is [K, T], got {list(rollout.shape)}"
            )
        size = t // self.num_minibatches
        perms = torch.stack([torch.randperm(t, generator=g) for g in self.generators])
        flat = (perms + t * torch.arange(k).unsqueeze(1)).to(rollout.device)
        steps = rollout.reshape(-1)
        for i in range(self.num_minibatches):
            yield steps[flat[:, i * size : (i + 1) * size].reshape(-1)].reshape(k, size)

    def seed_state(self, k: int) -> torch.Tensor:
        return self.generators[k].get_state()

    def load_seed_states(self, states: Sequence[torch.Tensor]) -> None:
        for g, s in zip(self.generators, states, strict=True):
            g.set_state(s)
