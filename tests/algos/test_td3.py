"""TD3 through the real ``TD3Loss``: delayed updates, clipped target noise, mask routing."""

from __future__ import annotations

import pytest
import torch

from tests.algos.agents import make_agent as make_batched_agent

TRAINED_BY = {  # loss -> masks it must train
    "none": {"critic": [], "actor": []},
    "critic": {"critic": ["critic"], "actor": []},
    "actor": {"critic": [], "actor": ["actor"]},
    "separate": {"critic": ["critic"], "actor": ["actor"]},
    "shared": {"critic": ["shared"], "actor": ["shared"]},
}


def make_agent(mode: str, overrides: tuple[str, ...] = ()):
    agent, _, batch = make_batched_agent("td3", mode, overrides=overrides)
    return agent, batch


def snapshot(agent) -> dict[str, list[torch.Tensor]]:
    loss = agent.loss
    groups = {
        "actor": loss.actor_network_params,
        "critic": loss.qvalue_network_params,
        "target_actor": loss.target_actor_network_params,
        "target_critic": loss.target_qvalue_network_params,
    }
    out = {
        k: [p.detach().clone() for p in v.values(True, True) if p.dtype.is_floating_point]
        for k, v in groups.items()
    }
    out.update({f"mask:{n}": [m.phi.detach().clone()] for n, m in agent.method.masks.items()})
    return out


def moved(before, after) -> set[str]:
    return {k for k in before if any(not torch.equal(a, b) for a, b in zip(before[k], after[k], strict=True))}


def test_actor_and_targets_update_on_exactly_every_second_step():
    agent, batch = make_agent("critic")
    pattern = []
    for _ in range(6):
        before = snapshot(agent)
        agent.update(batch.clone())
        pattern.append(moved(before, snapshot(agent)))
    critic_every_step = {"critic", "mask:critic"}
    delayed = {"actor", "target_actor", "target_critic"}
    for i, changed in enumerate(pattern, start=1):
        expected = critic_every_step | (delayed if i % 2 == 0 else set())
        assert changed == expected, f"update {i}: {sorted(changed)}"


@pytest.mark.parametrize("mode", list(TRAINED_BY))
def test_one_cycle_moves_exactly_the_parameters_it_should(mode):
    agent, batch = make_agent(mode)
    before = snapshot(agent)
    agent.update(batch.clone())
    agent.update(batch.clone())
    expected = {"actor", "critic", "target_actor", "target_critic"} | {
        f"mask:{n}" for n in agent.method.masks
    }
    assert moved(before, snapshot(agent)) == expected


@pytest.mark.parametrize("mode", [m for m in TRAINED_BY if m != "none"])
def test_each_loss_reaches_exactly_its_masks(mode):
    agent, batch = make_agent(mode)
    phis = {n: m.phi for n, m in agent.method.masks.items()}

    def reference(loss_value):  # [K, B] per-sample losses: each seed's mean, summed over seeds
        grads = torch.autograd.grad(
            loss_value.mean(-1).sum(), list(phis.values()), allow_unused=True, retain_graph=True
        )
        return {n: None if g is None else g.clone() for n, g in zip(phis, grads, strict=True)}

    for p in phis.values():
        p.grad = None
    streams = agent.noise.state_dict()  # the update draws the same smoothing noise again
    with agent.smoothing.drawn((*batch.batch_size, batch["action"].shape[-1]), batch.device):
        expected_critic = reference(agent.loss.value_loss(batch.clone())[0])
    agent.noise.load_state_dict(streams)
    agent.update_critic(batch.clone())
    for name, phi in phis.items():
        if name in TRAINED_BY[mode]["critic"]:
            torch.testing.assert_close(phi.grad, expected_critic[name])
        else:
            assert phi.grad is None
        phi.grad = None

    expected_actor = reference(agent.loss.actor_loss(batch.clone())[0])
    agent.update_actor(batch.clone())
    for name, phi in phis.items():
        if name in TRAINED_BY[mode]["actor"]:
            assert expected_actor[name] is not None
            torch.testing.assert_close(phi.grad, expected_actor[name])
        else:
            assert phi.grad is None


def test_actor_loss_would_reach_the_critic_mask_without_routing():
    # Guards the test above: Q(alpha s, mu(s)) depends on the critic's mask in mode "critic".
    agent, batch = make_agent("critic")
    phi = agent.method.masks["critic"].phi
    (grad,) = torch.autograd.grad(agent.loss.actor_loss(batch.clone())[0].sum(), [phi])
    assert grad.abs().sum() > 0


def target_next_values(agent, batch, noise: torch.Tensor) -> torch.Tensor:
    """min_i Q'_i(s', clamp(mu'(s') + noise, -1, 1)), as TD3's target computes it."""
    loss = agent.loss
    next_td = batch["next"].clone()
    with torch.no_grad(), loss.target_actor_network_params.to_module(loss.actor_network):
        next_td = loss.actor_network(next_td)  # outside ``drawn``: no smoothing of its own
        next_td["action"] = (next_td["action"] + noise).clamp(-1, 1)
        values = loss._vmap_qvalue_network00(
            next_td.expand(loss.num_qvalue_nets, *next_td.batch_size), loss.target_qvalue_network_params
        )["state_action_value"]
    return values.squeeze(-1).min(0).values


def test_target_smoothing_noise_is_each_seeds_own_draw_clipped():
    agent, _, batch = make_batched_agent(
        "td3", "critic", seeds=(0, 1), overrides=("algo.target_noise=3.0", "algo.target_noise_clip=0.5")
    )
    assert agent.loss.policy_noise == 0.0  # TorchRL's own draw adds nothing
    shape = (*batch.batch_size, batch["action"].shape[-1])
    streams = agent.noise.state_dict()
    used = []
    for global_seed in (4, 5):  # the global generator plays no part
        agent.noise.load_state_dict(streams)
        torch.manual_seed(global_seed)
        with agent.smoothing.drawn(shape, batch.device):
            used.append(agent.loss.value_loss(batch.clone())[1]["next_state_value"])
    torch.testing.assert_close(used[0], used[1], rtol=0, atol=0)
    eps = torch.stack(
        [torch.randn(shape[1:], generator=torch.Generator().set_state(s)) for s in streams]
    )  # seed k's draw from its own exploration stream
    torch.testing.assert_close(used[0], target_next_values(agent, batch, (3.0 * eps).clamp(-0.5, 0.5)))
    assert not torch.allclose(used[0], target_next_values(agent, batch, 3.0 * eps))  # unclipped


def test_exploration_noise_is_added_and_clipped_to_bounds_but_not_at_evaluation():
    from torchrl.envs import ExplorationType, set_exploration_type

    agent, batch = make_agent("critic", ("algo.exploration_noise=5.0",))
    td = batch[:, :32].clone()
    with torch.no_grad():
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            clean = agent.policy(td.clone())["action"]
        noisy = agent.policy(td.clone())["action"]
    assert noisy.abs().max() <= 1.0 and (noisy.abs() == 1.0).any()
    assert not torch.allclose(clean, noisy)
    assert clean.abs().max() < 1.0
