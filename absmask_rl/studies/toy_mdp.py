"""The random toy MDP of §6.2 and its ground-truth Q-values.

The generator is ``RandMDP`` of Yang et al. (2022, "Overcoming the spectral bias of neural value
approximation"): a state ``s`` in [0, 1], two actions, and for each action a deterministic next
state given by the continuous piecewise-linear map through ``(0, v0), (k0, v1), (k1, v2), (1, v3)``.
The reward is the current state, ``r(s, a) = s``. From ``numpy.random.RandomState(seed)`` the
generator draws, in this order, an initial state, the kinks ``rand(2, 2)`` (sorted per action) and
the node values ``rand(2, 4)``; keeping that order keeps MDP seed 0 the MDP of the paper's figures.

Ground truth (§6.2): the state space is discretised to ``linspace(0, 1, n)``, each next state is
snapped to the nearest grid point and value iteration runs to a sup-norm change below ``tol``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

N_ACTIONS = 2


@dataclass(frozen=True)
class RandMDP:
    """Kinks ``(2, 2)`` and node values ``(2, 4)`` of the two actions' piecewise-linear maps."""

    initial_state: float
    kinks: np.ndarray
    values: np.ndarray

    @classmethod
    def generate(cls, seed: int) -> RandMDP:
        rng = np.random.RandomState(seed)
        initial_state = float(rng.rand())
        kinks = np.sort(rng.rand(N_ACTIONS, 2), axis=-1)
        values = rng.rand(N_ACTIONS, 4)
        return cls(initial_state, kinks, values)

    @property
    def nodes(self) -> np.ndarray:
        """The x coordinates ``(0, k0, k1, 1)`` of each action's map, shape ``(2, 4)``."""
        zeros, ones = np.zeros((N_ACTIONS, 1)), np.ones((N_ACTIONS, 1))
        return np.concatenate([zeros, self.kinks, ones], axis=-1)

    def next_state(self, state: Tensor, action: Tensor) -> Tensor:
        """The deterministic next state for any batch shape (``action`` holds 0 or 1)."""
        nodes = torch.as_tensor(self.nodes, dtype=state.dtype, device=state.device)
        values = torch.as_tensor(self.values, dtype=state.dtype, device=state.device)
        action = action.long()
        kinks = nodes[action, 1:3]
        segment = (state.unsqueeze(-1) >= kinks).sum(-1).clamp_max(2).unsqueeze(-1)
        x_lo = nodes[action].gather(-1, segment).squeeze(-1)
        x_hi = nodes[action].gather(-1, segment + 1).squeeze(-1)
        v_lo = values[action].gather(-1, segment).squeeze(-1)
        v_hi = values[action].gather(-1, segment + 1).squeeze(-1)
        width = (x_hi - x_lo).clamp_min(torch.finfo(state.dtype).tiny)
        return v_lo + (v_hi - v_lo) * (state - x_lo) / width

    @staticmethod
    def reward(state: Tensor) -> Tensor:
        """``r(s, a) = s``: the reward is the state the action is taken in."""
        return state


@dataclass(frozen=True)
class DiscreteMDP:
    """The grid MDP: ``states`` (n), ``rewards`` (n, 2) and ``next_index`` (n, 2) into the grid."""

    states: np.ndarray
    rewards: np.ndarray
    next_index: np.ndarray


def discretise(mdp: RandMDP, n_states: int) -> DiscreteMDP:
    """Snap ``mdp`` to ``linspace(0, 1, n_states)`` (nearest grid point, first on ties)."""
    states = np.linspace(0.0, 1.0, n_states)
    grid = torch.as_tensor(states, dtype=torch.float64)
    next_index = np.empty((n_states, N_ACTIONS), dtype=np.int64)
    for action in range(N_ACTIONS):
        nxt = mdp.next_state(grid, torch.full((n_states,), action)).numpy()
        next_index[:, action] = np.abs(states[None, :] - nxt[:, None]).argmin(-1)
    rewards = np.repeat(states[:, None], N_ACTIONS, axis=1)
    return DiscreteMDP(states, rewards, next_index)


def bellman_optimality(q: np.ndarray, mdp: DiscreteMDP, gamma: float) -> np.ndarray:
    """``(T Q)(s, a) = r(s, a) + gamma * max_a' Q(s'(s, a), a')``."""
    return mdp.rewards + gamma * q.max(-1)[mdp.next_index]


def value_iteration(mdp: DiscreteMDP, gamma: float, tol: float = 1e-5) -> tuple[np.ndarray, int]:
    """``Q*`` on the grid (iterate ``T`` from 0 until the sup-norm change is below ``tol``)."""
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"value iteration needs 0 <= gamma < 1, got {gamma}")
    q = np.zeros_like(mdp.rewards)
    iterations = 0
    while True:
        new = bellman_optimality(q, mdp, gamma)
        iterations += 1
        change = np.abs(new - q).max()
        q = new
        if change < tol:
            return q, iterations
