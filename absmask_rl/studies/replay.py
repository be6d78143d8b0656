"""A replay buffer per seed, stored as one ``(S, capacity)`` ring of tensors (§6.2).

All seeds of the toy study step in lockstep (fixed-length episodes), so they share the write
position and fill level, but each seed samples only its own transitions, with indices drawn from
its own generator (uniform with replacement, like TorchRL's ``RandomSampler``). A sample is a
``TensorDict`` of batch size ``(S, batch)`` with the keys ``DQNLoss`` reads.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor


class SeedReplay:
    """``capacity`` transitions for each of ``n_seeds`` seeds, oldest overwritten first."""

    def __init__(self, n_seeds: int, capacity: int, n_inputs: int) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be > 0, got {capacity}")
        self.capacity = capacity
        self.observation = torch.zeros(n_seeds, capacity, n_inputs)
        self.next_observation = torch.zeros(n_seeds, capacity, n_inputs)
        self.action = torch.zeros(n_seeds, capacity, dtype=torch.long)
        self.reward = torch.zeros(n_seeds, capacity, 1)
        self.done = torch.zeros(n_seeds, capacity, 1, dtype=torch.bool)
        self.terminated = torch.zeros(n_seeds, capacity, 1, dtype=torch.bool)
        self.position = 0
        self.size = 0
        self._rows = torch.arange(n_seeds).unsqueeze(-1)

    def add(
        self,
        observation: Tensor,
        action: Tensor,
        reward: Tensor,
        next_observation: Tensor,
        done: bool,
        terminated: bool,
    ) -> None:
        """Append one transition per seed (tensors with leading dimension S)."""
        i = self.position
        self.observation[:, i] = observation
        self.action[:, i] = action
        self.reward[:, i, 0] = reward
        self.next_observation[:, i] = next_observation
        self.done[:, i] = done
        self.terminated[:, i] = terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def indices(self, uniforms: Tensor) -> Tensor:
        """Map uniforms in [0, 1) of shape (S, batch) to stored positions."""
        return (uniforms * self.size).long().clamp_max(self.size - 1)

    def sample(self, index: Tensor) -> TensorDict:
        """The transitions at ``index`` (S, batch), as a ``(S, batch)`` TensorDict."""
        rows = self._rows
        return TensorDict(
            {
                "observation": self.observation[rows, index],
                "action": self.action[rows, index],
                "next": {
                    "observation": self.next_observation[rows, index],
                    "reward": self.reward[rows, index],
                    "done": self.done[rows, index],
                    "terminated": self.terminated[rows, index],
                },
            },
            batch_size=index.shape,
        )
