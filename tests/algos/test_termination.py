"""Bootstrapping stops at a terminal state, not at a time limit: SAC's and TD3's targets and
PPO's GAE read ``terminated``, not ``done``. Gymnasium's Hopper, Walker2d, Ant and Humanoid
terminate (DMC's tasks only time out), so a bug here would stay invisible on the paper's tasks."""

from __future__ import annotations

import pytest
import torch

from tests.algos.agents import make_agent

# Row 0 ends in a terminal state, row 1 at a time limit, row 2 goes on.
TERMINATED = torch.tensor([True, False, False])
TRUNCATED = torch.tensor([False, True, False])


def with_ends(batch, terminated=TERMINATED, truncated=TRUNCATED):
    out = batch.clone()
    shape = out["next", "done"].shape
    t = terminated.expand(shape[0], -1).reshape(shape)
    u = truncated.expand(shape[0], -1).reshape(shape)
    out["next", "terminated"], out["next", "truncated"], out["next", "done"] = t, u, t | u
    return out


def off_policy_target(algo, agent, batch):
    torch.manual_seed(0)  # TD3's target smoothing noise comes from the global generator
    if algo == "sac":
        return agent.loss._compute_target_v2(agent.draw_noise(batch))
    _, metadata = agent.loss.value_loss(batch)
    return metadata["target_value"]


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_targets_bootstrap_a_time_limit_but_not_a_terminal_state(algo):
    agent, _, batch = make_agent(algo, "critic")
    batch = batch[:, :3].clone()
    reward = batch["next", "reward"].squeeze(-1)
    noise = agent.noise.generators[0].get_state()
    ended = off_policy_target(algo, agent, with_ends(batch))
    agent.noise.generators[0].set_state(noise)
    going_on = off_policy_target(
        algo, agent, with_ends(batch, torch.zeros(3, dtype=bool), torch.zeros(3, dtype=bool))
    )
    assert torch.equal(ended[:, 0], reward[:, 0])  # terminal: the reward alone
    assert not torch.allclose(going_on[:, 0], reward[:, 0])
    assert torch.equal(ended[:, 1], going_on[:, 1])  # time limit: bootstrapped as if it went on
    assert not torch.allclose(ended[:, 1], reward[:, 1])


def test_gae_bootstraps_a_time_limit_but_not_a_terminal_state():
    agent, _, batch = make_agent("ppo", "critic")
    gamma = agent.advantage.gamma
    td = with_ends(batch[:, :3])
    with torch.no_grad():
        agent.advantage(td)
    advantage, value = td["advantage"].squeeze(-1), td["state_value"].squeeze(-1)
    next_value, reward = td["next", "state_value"].squeeze(-1), td["next", "reward"].squeeze(-1)
    torch.testing.assert_close(advantage[:, 0], reward[:, 0] - value[:, 0])
    torch.testing.assert_close(advantage[:, 1], reward[:, 1] + gamma * next_value[:, 1] - value[:, 1])
    assert not torch.allclose(next_value[:, 0], torch.zeros_like(next_value[:, 0]))
