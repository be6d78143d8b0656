"""The probe's donor states: another live state of the same seed, from any of its episodes."""

from __future__ import annotations

import torch

from absmask_rl.report.probe import _donors


def test_donors_come_from_the_same_seeds_live_states_of_every_episode():
    steps, seeds, episodes = 6, 2, 3
    # each state names itself: (seed, episode, step) in its three inputs
    grid = torch.stack(
        torch.meshgrid(torch.arange(steps), torch.arange(seeds), torch.arange(episodes), indexing="ij"), -1
    ).float()  # [T, K, E, 3]: step, seed, episode
    states = grid.reshape(steps, seeds * episodes, 3)
    live = torch.ones(steps, seeds * episodes, dtype=torch.bool)
    live[4:, 0] = False  # seed 0's first episode ended at step 4
    donors = _donors(states, live, seeds, torch.Generator().manual_seed(0))
    assert donors.shape == states.shape
    torch.testing.assert_close(donors[..., 1], states[..., 1])  # always the same seed
    assert not ((donors[..., 1] == 0) & (donors[..., 2] == 0) & (donors[..., 0] >= 4)).any()  # never dead
    own_episode = donors[..., 2] == states[..., 2]
    assert own_episode.float().mean() < 0.6  # most donors come from another episode
