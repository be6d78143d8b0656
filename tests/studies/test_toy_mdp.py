"""Study B's MDP: the RandMDP generator, its piecewise-linear dynamics and the ground truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from absmask_rl.studies.toy_mdp import RandMDP, bellman_optimality, discretise, value_iteration


def test_generator_is_deterministic_and_draws_in_the_documented_order() -> None:
    mdp = RandMDP.generate(0)
    again = RandMDP.generate(0)
    np.testing.assert_array_equal(mdp.kinks, again.kinks)
    np.testing.assert_array_equal(mdp.values, again.values)
    rng = np.random.RandomState(0)
    assert mdp.initial_state == rng.rand()
    np.testing.assert_array_equal(mdp.kinks, np.sort(rng.rand(2, 2), axis=-1))
    np.testing.assert_array_equal(mdp.values, rng.rand(2, 4))
    assert (np.diff(mdp.kinks, axis=-1) >= 0).all()
    other = RandMDP.generate(1)
    assert not np.array_equal(mdp.values, other.values)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_map_passes_through_the_nodes_and_is_continuous_at_the_kinks(seed: int) -> None:
    mdp = RandMDP.generate(seed)
    nodes = torch.as_tensor(mdp.nodes)
    for a in (0, 1):
        action = torch.full((4,), a)
        torch.testing.assert_close(mdp.next_state(nodes[a], action), torch.as_tensor(mdp.values[a]))
        for k in mdp.kinks[a]:
            eps = 1e-9
            s = torch.tensor([k - eps, k + eps], dtype=torch.float64)
            left, right = mdp.next_state(s, torch.full((2,), a))
            assert abs(float(left - right)) < 1e-6
        # Linear on each segment: the midpoint maps to the mean of the end values.
        mids = (nodes[a, :-1] + nodes[a, 1:]) / 2
        expected = torch.as_tensor((mdp.values[a, :-1] + mdp.values[a, 1:]) / 2)
        torch.testing.assert_close(mdp.next_state(mids, torch.full((3,), a)), expected)


def test_map_stays_in_the_unit_interval_and_matches_numpy_interp() -> None:
    mdp = RandMDP.generate(0)
    s = torch.linspace(0, 1, 10_001, dtype=torch.float64)
    for a in (0, 1):
        nxt = mdp.next_state(s, torch.full_like(s, a, dtype=torch.long))
        assert nxt.min() >= 0 and nxt.max() <= 1
        np.testing.assert_allclose(nxt.numpy(), np.interp(s.numpy(), mdp.nodes[a], mdp.values[a]), atol=1e-12)


def test_batched_actions_pick_each_elements_own_map() -> None:
    mdp = RandMDP.generate(0)
    s = torch.tensor([0.3, 0.3], dtype=torch.float32)
    out = mdp.next_state(s, torch.tensor([0, 1]))
    ref = [np.interp(0.3, mdp.nodes[a], mdp.values[a]) for a in (0, 1)]
    np.testing.assert_allclose(out.numpy(), ref, rtol=1e-6)


def test_discretisation_snaps_to_the_nearest_grid_state() -> None:
    mdp = RandMDP.generate(0)
    grid = discretise(mdp, 20)
    np.testing.assert_array_equal(grid.states, np.linspace(0, 1, 20))
    np.testing.assert_array_equal(grid.rewards[:, 0], grid.states)
    np.testing.assert_array_equal(grid.rewards[:, 1], grid.states)
    for a in (0, 1):
        nxt = np.interp(grid.states, mdp.nodes[a], mdp.values[a])
        distance = np.abs(grid.states[grid.next_index[:, a]] - nxt)
        assert (distance <= 0.5 / 19 + 1e-12).all()
        assert (distance <= np.abs(grid.states[None, :] - nxt[:, None]).min(-1) + 1e-12).all()


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_value_iteration_satisfies_the_bellman_equation(gamma: float) -> None:
    grid = discretise(RandMDP.generate(0), 20)
    tol = 1e-5
    q, iterations = value_iteration(grid, gamma, tol)
    assert q.shape == (20, 2) and iterations > 1
    assert np.abs(bellman_optimality(q, grid, gamma) - q).max() < tol
    assert (q >= 0).all() and (q <= 1 / (1 - gamma) + 1e-9).all()
    # Bellman equation written out for one state and action, by hand.
    i, a = 7, 1
    j = grid.next_index[i, a]
    assert abs(q[i, a] - (grid.states[i] + gamma * q[j].max())) < tol


def test_value_iteration_rejects_a_discount_of_one() -> None:
    with pytest.raises(ValueError, match="gamma"):
        value_iteration(discretise(RandMDP.generate(0), 5), 1.0)
