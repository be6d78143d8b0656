"""MaDi (``mask=madi``): a state-conditioned masker trained by the critic loss only, through the
real ``SACLoss`` and ``TD3Loss``."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.algos.agent import trainable
from absmask_rl.methods.masks import GateRecord
from absmask_rl.modules.mask import ACTOR_INPUT_KEY, CRITIC_INPUT_KEY
from tests.algos.agents import make_agent


def masker_params(masks) -> list[torch.Tensor]:
    return list(masks.masks["madi"].parameters())


def grads_of(loss: torch.Tensor, params: list[torch.Tensor]) -> list[torch.Tensor | None]:
    return list(torch.autograd.grad(loss, params, allow_unused=True, retain_graph=True))


def test_sac_masker_gradient_is_exactly_the_critic_losss():
    agent, masks, batch = make_agent("sac", "madi")
    params = masker_params(masks)
    noise = agent.noise.state_dict()
    losses = agent.losses(batch.clone())
    agent.noise.load_state_dict(noise)  # the update below draws the same noise
    critic = grads_of(losses["critic"].sum(), params)
    actor = grads_of(losses["actor"].sum(), params)
    alpha = grads_of(losses["alpha"].sum(), params)
    assert all(g is not None and g.abs().sum() > 0 for g in critic)
    assert all(g is None for g in actor + alpha)
    agent.update(batch.clone())
    for p, g in zip(params, critic, strict=True):
        torch.testing.assert_close(p.grad, g)


def test_sac_actor_loss_would_reach_the_masker_without_routing():
    # Guards the test above: -Q(M(s) s, pi(s)) depends on the masker through the critic's view.
    agent, masks, batch = make_agent("sac", "madi")
    unrouted = agent.actor_terms(agent.draw_noise(batch.clone()))["actor"].sum()
    assert any(g is not None and g.abs().sum() > 0 for g in grads_of(unrouted, masker_params(masks)))


def test_td3_masker_is_reached_by_the_critic_step_only():
    agent, masks, batch = make_agent("td3", "madi")
    params = masker_params(masks)
    streams = agent.noise.state_dict()  # the update draws the same smoothing noise again
    with agent.smoothing.drawn((*batch.batch_size, batch["action"].shape[-1]), batch.device):
        expected = grads_of(agent.loss.value_loss(batch.clone())[0].mean(-1).sum(), params)
    agent.noise.load_state_dict(streams)
    agent.update_critic(batch.clone())
    for p, g in zip(params, expected, strict=True):
        assert g.abs().sum() > 0
        torch.testing.assert_close(p.grad, g)
        p.grad = None
    agent.update_actor(batch.clone())
    assert all(p.grad is None for p in params)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_updates_move_masker_critic_and_actor_and_the_loss_holds_no_masker_copy(algo):
    agent, masks, batch = make_agent(algo, "madi")
    before = [p.detach().clone() for p in masker_params(masks)]
    actor = [p.detach().clone() for p in trainable(agent.loss.actor_network_params)]
    critic = [p.detach().clone() for p in trainable(agent.loss.qvalue_network_params)]
    for _ in range(2):  # TD3: the actor steps every second update
        agent.update(batch.clone())
    assert all(not torch.equal(a, b) for a, b in zip(before, masker_params(masks), strict=True))
    assert all(
        not torch.equal(a, b) for a, b in zip(actor, trainable(agent.loss.actor_network_params), strict=True)
    )
    assert all(
        not torch.equal(a, b)
        for a, b in zip(critic, trainable(agent.loss.qvalue_network_params), strict=True)
    )
    # The masker is not a parameter of the loss: no functional or lagging target copy of it.
    loss_params = {id(p) for p in agent.loss.parameters()}
    assert not any(id(p) in loss_params for p in masker_params(masks))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_actor_critics_and_targets_apply_the_current_masker(algo):
    agent, masks, batch = make_agent(algo, "madi")
    for _ in range(3):
        agent.update(batch.clone())
    masker = masks.masks["madi"]
    td = batch[:, :8].clone()
    masks.reads("actor", 0).module(td)
    masks.reads("critic", 0).module(td)
    gated = masker(td["observation"]) * td["observation"]
    torch.testing.assert_close(td[ACTOR_INPUT_KEY], gated)
    torch.testing.assert_close(td[CRITIC_INPUT_KEY], gated)
    assert not td[ACTOR_INPUT_KEY].requires_grad or td[ACTOR_INPUT_KEY].grad_fn is None
    # The target critics, as the loss calls them, gate with the same live masker.
    loss = agent.loss
    nxt = batch["next"][:, :8].clone()
    nxt["action"] = batch["action"][:, :8]
    target = loss.target_qvalue_network_params
    with torch.no_grad():
        if algo == "sac":
            values = loss._vmap_qnetworkN0(nxt.clone(), target)["state_action_value"]
        else:  # TD3Loss calls its critics on a copy of the batch per critic
            expanded = nxt.clone().expand(loss.num_qvalue_nets, *nxt.batch_size)
            values = loss._vmap_qvalue_network00(expanded, target)["state_action_value"]
        template = loss.qvalue_network
        for i in range(loss.num_qvalue_nets):
            with target[i].to_module(template):
                obs = nxt["observation"]
                manual = template[-1].module(torch.cat([masker(obs) * obs, nxt["action"]], -1))
            torch.testing.assert_close(values[i], manual)


def test_the_gate_depends_on_the_state_and_lies_in_the_unit_interval():
    _, masks, batch = make_agent("sac", "madi")
    masker = masks.masks["madi"]
    with torch.no_grad():
        for p in masker.parameters():
            p.mul_(20.0)  # saturating gates: the sigmoid's ends are still in [0, 1]
        gates = masker(batch["observation"])
    assert gates.shape == batch["observation"].shape
    assert gates.min() >= 0 and gates.max() <= 1
    assert not torch.allclose(gates[:, 0], gates[:, 1])  # two states, two different gates


def test_the_gate_record_is_the_mean_and_spread_over_the_states_seen():
    record = GateRecord(n_seeds=2, n_inputs=3)
    assert record.mean() is None and record.spread() is None
    gates = torch.rand(2, 10, 3)
    record.add(gates[:, :4])
    record.add(gates[:, 4:].reshape(12, 3))  # seed-major, as a batched env's sub-envs
    torch.testing.assert_close(record.mean(), gates.mean(1))
    torch.testing.assert_close(record.spread(), gates.std(1, unbiased=False).mean(-1))
    record.reset()
    assert record.count == 0


def test_a_madi_batch_keeps_its_seeds_apart():
    agent, masks, batch = make_agent("sac", "madi", seeds=(3, 4))
    alone, alone_masks, _ = make_agent("sac", "madi", seeds=(4,))
    for a, b in zip(masker_params(masks), masker_params(alone_masks), strict=True):
        torch.testing.assert_close(a[1:2], b)  # seed 4 starts as seed 4 alone
    state = agent.seed_state_dict(1)
    alone.load_seed_state_dicts([state])
    for a, b in zip(masker_params(masks), masker_params(alone_masks), strict=True):
        assert torch.equal(a[1:2], b)


def test_the_training_record_is_the_gates_of_the_sampled_batch():
    agent, masks, batch = make_agent("sac", "madi")
    masker = masks.masks["madi"]
    with torch.no_grad():
        states = torch.cat([batch["observation"], batch["next", "observation"]], 1)
        gates = masker(states)  # before the update: the masker the update's forward passes use
    assert masks.scores("train") == ({"madi": None}, {"madi": None})  # no state seen yet
    agent.update(batch.clone())
    alphas, spreads = masks.scores("train", reset=True)
    torch.testing.assert_close(alphas["madi"], gates.mean(1))
    torch.testing.assert_close(spreads["madi"], gates.std(1, unbiased=False).mean(-1))
    assert masks.scores("eval") == (
        {"madi": None},
        {"madi": None},
    )  # an evaluation records only while it runs
    assert masks.scores("train") == ({"madi": None}, {"madi": None})  # reset once read
