"""``routed()``: the mask in front of plain PyTorch networks, its gradient reaching ``phi`` only from
the loss(es) the routing names (the paper's Eq. 2), for one mask or a seed batch of masks."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from absmask_rl.modules.mask import InputMask, StochasticGates
from absmask_rl.modules.routing import ROUTINGS, routed

N, B, A = 5, 8, 2


def masks_for(mode: str, n_seeds: int = 1):
    if mode == "separate":
        return InputMask(N, n_seeds=n_seeds), InputMask(N, n_seeds=n_seeds)
    return InputMask(N, n_seeds=n_seeds)


def networks(mode: str):
    """A routed actor ``s -> a`` and critic ``(s, a) -> Q``, each its view then a linear layer."""
    torch.manual_seed(0)
    r = routed(masks_for(mode), mode)
    actor = nn.Sequential(r.actor, nn.Linear(N, A), nn.Tanh())
    critic_net = nn.Linear(N + A, 1)

    def critic(s, a):
        return critic_net(torch.cat([r.critic(s), a], -1))

    return r, actor, critic


def losses(actor, critic, s):
    """A critic regression loss on fixed actions and an actor loss ``-Q(s, pi(s))`` (SAC/TD3)."""
    a = torch.rand(B, A)
    return {
        "critic": ((critic(s, a) - 1.0) ** 2).mean(),
        "actor": -critic(s, actor(s)).mean(),
    }


def grads(r, loss) -> dict[str, bool]:
    """Which mask (``actor``/``critic`` view's) got a nonzero gradient from ``loss.backward()``."""
    for m in r.masks():
        m.phi.grad = None
    loss.backward()
    return {
        name: getattr(r, name).mask.phi.grad is not None
        and bool(getattr(r, name).mask.phi.grad.abs().sum() > 0)
        for name in ("actor", "critic")
    }


# loss -> whether it reaches the mask behind the (actor view, critic view); with critic_fixed
EXPECTED = {
    "critic": {"critic": (True, True), "actor": (False, False)},
    "actor": {"critic": (False, False), "actor": (True, True)},
    "separate": {"critic": (False, True), "actor": (True, False)},
    "shared": {"critic": (True, True), "actor": (True, True)},
}


@pytest.mark.parametrize("mode", ROUTINGS)
def test_only_the_designated_loss_reaches_the_mask(mode):
    r, actor, critic = networks(mode)
    s = torch.rand(B, N) + 0.5
    ls = losses(actor, critic, s)
    got = grads(r, ls["critic"])
    assert (got["actor"], got["critic"]) == EXPECTED[mode]["critic"]
    s2 = torch.rand(B, N) + 0.5
    with r.critic_fixed():
        actor_loss = losses(actor, critic, s2)["actor"]
    got = grads(r, actor_loss)
    assert (got["actor"], got["critic"]) == EXPECTED[mode]["actor"]
    assert r.critic.detach == (mode == "actor"), "critic_fixed must restore the critic's view"


@pytest.mark.parametrize("mode", ["critic", "separate"])
def test_without_critic_fixed_the_actor_loss_reaches_the_critic_mask_through_the_critic(mode):
    r, actor, critic = networks(mode)
    got = grads(r, losses(actor, critic, torch.rand(B, N) + 0.5)["actor"])
    assert got["critic"], "the actor loss -Q(alpha * s, pi(s)) depends on the critic's live view"


@pytest.mark.parametrize("mode", ROUTINGS)
def test_parameters_name_the_mask_each_loss_trains(mode):
    r = routed(masks_for(mode), mode)
    actor_mask, critic_mask = r.actor.mask, r.critic.mask
    trains = {loss: EXPECTED[mode][loss] for loss in ("actor", "critic")}
    for loss, (via_actor_view, via_critic_view) in trains.items():
        expect = []
        if loss == "actor" and via_actor_view or loss == "critic" and via_critic_view:
            expect = [(actor_mask if loss == "actor" else critic_mask).phi]
        assert [id(p) for p in r.parameters(loss)] == [id(p) for p in expect]
    assert len(r.masks()) == (2 if mode == "separate" else 1)


def test_the_views_are_not_parameters_of_the_networks_and_a_rebuilt_target_sees_the_live_mask():
    r = routed(InputMask(N), "critic")
    critic = nn.Sequential(r.critic, nn.Linear(N, 1))
    target = nn.Sequential(r.critic, nn.Linear(N, 1))
    target.load_state_dict(critic.state_dict())
    phi = r.critic.mask.phi
    assert all(p is not phi for p in critic.parameters()) and "phi" not in str(list(critic.state_dict()))
    opt = torch.optim.Adam(list(critic.parameters()) + r.parameters("critic"), lr=0.5)
    s = torch.rand(B, N)
    before = target(s).detach()
    opt.zero_grad()
    ((critic(s) - 3.0) ** 2).mean().backward()
    opt.step()
    with torch.no_grad():
        target[1].load_state_dict(critic[1].state_dict())
        assert not torch.equal(target(s), before)
        assert torch.allclose(target(s), critic(s)), "the target applies the online mask"


def test_one_mask_gates_an_input_n_and_a_batch_b_n():
    mask = InputMask(N)
    with torch.no_grad():
        mask.phi.copy_(torch.linspace(-2, 2, N))
    actor_view, critic_view = routed(mask, "critic")
    alpha = torch.sigmoid(torch.linspace(-2, 2, N))
    x = torch.rand(N)
    assert actor_view(x).shape == (N,) and torch.allclose(actor_view(x), alpha * x)
    xb = torch.rand(B, N)
    assert torch.allclose(critic_view(xb), alpha * xb)
    assert torch.allclose(critic_view(xb[:1]), alpha * xb[:1])


def test_a_seed_batch_of_masks_gates_each_seed_with_its_own_row_and_gradient():
    k = 3
    mask = InputMask(N, n_seeds=k)
    with torch.no_grad():
        mask.phi.copy_(torch.randn(k, N))
    r = routed(mask, "critic")
    x = torch.rand(k, B, N)
    alpha = torch.sigmoid(mask.phi.detach())
    assert torch.allclose(r.critic(x), alpha[:, None] * x)
    assert torch.allclose(r.actor(x.reshape(k * B, N)), (alpha[:, None] * x).reshape(k * B, N))
    weight = torch.zeros(k, 1, N)
    weight[1] = 1.0  # only seed 1's outputs enter the loss
    (r.critic(x) * weight).sum().backward()
    g = mask.phi.grad
    assert g[1].abs().sum() > 0 and g[0].abs().sum() == 0 and g[2].abs().sum() == 0


def test_stochastic_gates_route_the_same_way():
    r = routed(StochasticGates(N, sigma=0.5, weight=0.1), "actor")
    x, w = torch.rand(B, N), torch.ones(N, requires_grad=True)
    (r.critic(x) * w).sum().backward()
    assert r.actor.mask.phi.grad is None and w.grad is not None
    r.actor(x).sum().backward()
    assert r.actor.mask.phi.grad.abs().sum() > 0


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="trained_by"):
        routed(InputMask(N), "both")
    with pytest.raises(ValueError, match="pair"):
        routed(InputMask(N), "separate")
    m = InputMask(N)
    with pytest.raises(ValueError, match="distinct"):
        routed((m, m), "separate")
    with pytest.raises(ValueError, match="shape"):
        routed((InputMask(N), InputMask(N + 1)), "separate")
    with pytest.raises(ValueError, match="one mask"):
        routed((InputMask(N), InputMask(N)), "critic")
    with pytest.raises(TypeError):
        routed(nn.Linear(N, N), "critic")
    with pytest.raises(ValueError, match="loss"):
        routed(InputMask(N)).parameters("value")
