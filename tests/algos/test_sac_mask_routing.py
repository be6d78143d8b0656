"""Gradient routing of every mask mode through the real ``SACLoss`` (§4, Eq. 2)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from absmask_rl.modules.mask import ACTOR_INPUT_KEY, CRITIC_INPUT_KEY
from tests.algos.agents import make_agent as make_batched_agent

# Which mask each loss must reach (loss -> mask names), per mode.
EXPECTED_GRADIENTS = {
    "critic": {"critic": ["critic"], "actor": []},
    "actor": {"critic": [], "actor": ["actor"]},
    "separate": {"critic": ["critic"], "actor": ["actor"]},
    "shared": {"critic": ["shared"], "actor": ["shared"]},
}


def make_agent(mode: str, seed: int = 0, gate: str = "sigmoid"):
    overrides = [] if gate == "sigmoid" else ["mask=stg", f"mask.routing={mode}", "mask.lam=0.1"]
    return make_batched_agent("sac", mode, seeds=(seed,), overrides=overrides)


def loss_gradients(agent, batch: TensorDict) -> dict[str, dict[str, torch.Tensor]]:
    """d(loss)/d(phi) of each loss taken alone, with the same action samples as the next update
    (the per-seed noise generators are rewound after the forward)."""
    phis = {name: m.phi for name, m in agent.method.masks.items()}
    noise_state = agent.noise.state_dict()
    losses = agent.losses(batch.clone())
    agent.noise.load_state_dict(noise_state)
    out = {}
    for loss_name in ("critic", "actor"):
        grads = torch.autograd.grad(
            losses[loss_name].sum(), list(phis.values()), retain_graph=True, allow_unused=True
        )
        out[loss_name] = {
            n: torch.zeros_like(p) if g is None else g for (n, p), g in zip(phis.items(), grads, strict=True)
        }
    return out


@pytest.mark.parametrize("gate", ["sigmoid", "stg"])
@pytest.mark.parametrize("mode", list(EXPECTED_GRADIENTS))
def test_each_mask_gets_gradient_from_exactly_its_losses(mode, gate):
    agent, masks, batch = make_agent(mode, gate=gate)
    reference = loss_gradients(agent, batch)
    agent.update(batch.clone())
    for name, mask in masks.masks.items():
        expected = sum(
            (reference[loss][name] for loss, names in EXPECTED_GRADIENTS[mode].items() if name in names),
            torch.zeros_like(mask.phi),
        )
        assert expected.abs().sum() > 0
        torch.testing.assert_close(mask.phi.grad, expected)


def test_actor_loss_does_reach_the_critic_mask_unless_routed():
    # Guards the test above: in mode "critic" the actor loss depends on the mask through Q(alpha s, pi),
    # so only the routing (the critic's view detached inside the actor loss) keeps that gradient out.
    agent, masks, batch = make_agent("critic")
    phi = masks.masks["critic"].phi
    unrouted = agent.actor_terms(agent.draw_noise(batch.clone()))["actor"].sum()
    assert torch.autograd.grad(unrouted, [phi])[0].abs().sum() > 0
    assert loss_gradients(agent, batch)["actor"]["critic"].abs().sum() == 0
    assert not masks.routed.critic.detach  # the critic loss still trains it


@pytest.mark.parametrize("mode", ["none", *EXPECTED_GRADIENTS])
def test_one_update_moves_exactly_the_parameters_it_should(mode):
    agent, masks, batch = make_agent(mode)
    loss = agent.loss
    groups = {
        "actor": loss.actor_network_params,
        "critic": loss.qvalue_network_params,
        "target_critic": loss.target_qvalue_network_params,
    }
    before = {k: v.clone() for k, v in groups.items()}
    phi_before = {n: m.phi.detach().clone() for n, m in masks.masks.items()}
    log_alpha = loss.log_alpha.detach().clone()
    agent.update(batch.clone())
    for name, params in groups.items():
        changed = [
            not torch.equal(a, b)
            for a, b in zip(params.values(True, True), before[name].values(True, True), strict=True)
        ]
        assert all(changed), f"{name}: not every parameter moved"
    assert not torch.equal(loss.log_alpha, log_alpha)
    for name, mask in masks.masks.items():
        assert not torch.equal(mask.phi, phi_before[name]), f"mask {name} did not move"
    # The mask is never copied into the loss's (target) parameters: one live phi per mask.
    for params in groups.values():
        assert not any("phi" in ".".join(k) for k in params.keys(True, True))
    loss_params = {id(p) for p in loss.parameters()}
    assert not any(id(m.phi) in loss_params for m in masks.masks.values())


@pytest.mark.parametrize("mode", ["critic", "actor", "shared"])
def test_actor_and_critic_see_the_same_alpha_when_sharing(mode):
    agent, masks, batch = make_agent(mode)
    td = batch[:, :5].clone()
    agent.actor(td)
    masks.reads("critic", 0).module(td)
    mask = next(iter(masks.masks.values()))
    torch.testing.assert_close(td[ACTOR_INPUT_KEY], td[CRITIC_INPUT_KEY])
    torch.testing.assert_close(td[ACTOR_INPUT_KEY], mask.alpha() * td["observation"])


def test_separate_masks_are_distinct_objects():
    _, masks, _ = make_agent("separate")
    assert masks.routed.actor.mask is not masks.routed.critic.mask
    assert not masks.routed.actor.detach and not masks.routed.critic.detach


def test_q_network_masks_the_observation_but_not_the_action():
    agent, masks, batch = make_agent("critic")
    with torch.no_grad():
        masks.masks["critic"].phi.uniform_(-3, 3)
    td = batch[:, :8].clone()
    q_nets = agent.loss.qvalue_network  # the functional template, used with each net's params
    params = agent.loss.qvalue_network_params[0]
    with params.to_module(q_nets):
        out = q_nets(td.clone())["state_action_value"]
        mlp = q_nets[-1].module
        alpha = masks.masks["critic"].alpha()
        manual = mlp(torch.cat([alpha * td["observation"], td["action"]], -1))
    torch.testing.assert_close(out, manual)


def test_target_critics_use_the_online_mask_after_updates():
    agent, masks, batch = make_agent("critic")
    for _ in range(5):
        agent.update(batch.clone())
    alpha = masks.masks["critic"].alpha().detach()
    assert (alpha - 0.5).abs().max() > 1e-4  # the mask has moved away from its initial 0.5
    loss = agent.loss
    target, online = loss.target_qvalue_network_params, loss.qvalue_network_params
    assert not all(
        torch.equal(a, b) for a, b in zip(target.values(True, True), online.values(True, True), strict=True)
    )
    td = batch["next"][:, :8].clone()
    td["action"] = batch["action"][:, :8]
    values = loss._vmap_qnetworkN0(td.clone(), target)["state_action_value"]
    template = loss.qvalue_network
    for i in range(loss.num_qvalue_nets):
        with target[i].to_module(template):
            manual = template[-1].module(torch.cat([alpha * td["observation"], td["action"]], -1))
        torch.testing.assert_close(values[i], manual)


@pytest.mark.parametrize("mode", list(EXPECTED_GRADIENTS))
def test_a_network_sees_the_mask_detached_unless_its_loss_trains_it(mode):
    _, masks, batch = make_agent(mode)
    td = batch[:, :4].clone()
    masks.reads("actor", 0).module(td)
    masks.reads("critic", 0).module(td)
    trains = {loss for loss, names in EXPECTED_GRADIENTS[mode].items() if names}
    assert td[ACTOR_INPUT_KEY].requires_grad == ("actor" in trains)
    assert td[CRITIC_INPUT_KEY].requires_grad == ("critic" in trains)


def test_the_evaluated_policy_is_the_distributions_deterministic_sample():
    from torchrl.envs import ExplorationType, set_exploration_type

    agent, masks, batch = make_agent("critic")
    with torch.no_grad():
        for p in agent.loss.actor_network_params.values(True, True):
            p.mul_(30.0)  # large, saturating locs: the tanh's clamp matters too
        masks.masks["critic"].phi.uniform_(-3, 3)
    td = batch[:, :16].clone()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        evaluated = agent.actor(td.clone())["action"]
        dist = agent.loss.actor_network.get_dist(agent.policy.policy[0](td.clone()))
        expected = dist.deterministic_sample
    assert evaluated.abs().max() > 0.99
    torch.testing.assert_close(evaluated, expected)
