"""``mask=shared`` is one ablation in SAC and TD3: the mask has an optimizer of its own, stepped
once per update on the sum of the gradients of the losses that update computes (Eq. 2 with
``L`` = the sum of the losses that train the mask; :mod:`absmask_rl.algos.agent`)."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.algos.agent import MASK_OPTIMIZER
from tests.algos.agents import make_agent


def holders(agent, param: torch.Tensor) -> list[str]:
    return [
        name
        for name, opt in agent.optimizers.items()
        if any(p is param for g in opt.param_groups for p in g["params"])
    ]


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_shared_mask_is_stepped_by_its_own_optimizer_only(algo):
    agent, masks, _ = make_agent(algo, "shared")
    assert holders(agent, masks.masks["shared"].phi) == [MASK_OPTIMIZER]
    critic_lr = agent.optimizers["critic"].param_groups[0]["lr"]
    assert agent.optimizers[MASK_OPTIMIZER].param_groups[0]["lr"] == critic_lr  # mask.lr: null
    single, single_masks, _ = make_agent(algo, "critic")
    assert MASK_OPTIMIZER not in single.optimizers
    assert holders(single, single_masks.masks["critic"].phi) == ["critic"]


def reference_step(phi: torch.Tensor, grads: list[torch.Tensor], lr: float) -> torch.Tensor:
    """``phi`` after torch's Adam steps it once per gradient of ``grads``."""
    p = phi.detach().clone().requires_grad_()
    adam = torch.optim.Adam([p], lr=lr)
    for g in grads:
        p.grad = g.clone()
        adam.step()
    return p.detach()


def test_sac_steps_the_shared_mask_once_on_the_sum_of_both_gradients():
    agent, masks, batch = make_agent("sac", "shared", overrides=("algo.max_grad_norm=null",))
    phi = masks.masks["shared"].phi
    start = phi.detach().clone()
    streams = agent.noise.state_dict()
    losses = agent.losses(batch.clone())
    agent.noise.load_state_dict(streams)  # the update below draws the same noise
    (critic,) = torch.autograd.grad(losses["critic"].sum(), [phi], retain_graph=True)
    (actor,) = torch.autograd.grad(losses["actor"].sum(), [phi])
    assert critic.abs().sum() > 0 and actor.abs().sum() > 0
    agent.update(batch.clone())
    torch.testing.assert_close(phi.grad, critic + actor)
    lr = agent.optimizers[MASK_OPTIMIZER].param_groups[0]["lr"]
    torch.testing.assert_close(phi.detach(), reference_step(start, [critic + actor], lr))


def test_td3_steps_the_shared_mask_once_per_update_on_the_sum_of_that_updates_gradients():
    agent, masks, batch = make_agent("td3", "shared")  # policy_delay 2: the actor on update 2
    phi = masks.masks["shared"].phi
    start = phi.detach().clone()
    seen: dict[str, list[torch.Tensor]] = {"critic": [], "actor": [], MASK_OPTIMIZER: []}
    for name, opt in agent.optimizers.items():  # the mask's gradient as each optimizer steps
        opt.register_step_pre_hook(lambda *_, name=name: seen[name].append(phi.grad.clone()))
    actor_reference = []

    def actor_gradient(*_):  # the actor loss as the update computed it: after the critic's step
        (g,) = torch.autograd.grad(agent.loss.actor_loss(batch.clone())[0].mean(-1).sum(), [phi])
        actor_reference.append(g)

    agent.optimizers["actor"].register_step_pre_hook(actor_gradient)
    agent.update(batch.clone())
    agent.update(batch.clone())
    assert len(seen[MASK_OPTIMIZER]) == 2  # once per update, not once per loss
    critic_1, critic_2 = seen["critic"]  # the mask optimizer zeroes the gradient at each update
    torch.testing.assert_close(seen[MASK_OPTIMIZER][0], critic_1)  # update 1: the critic loss only
    assert actor_reference[0].abs().sum() > 0
    torch.testing.assert_close(seen[MASK_OPTIMIZER][1], critic_2 + actor_reference[0])
    lr = agent.optimizers[MASK_OPTIMIZER].param_groups[0]["lr"]
    expected = reference_step(start, seen[MASK_OPTIMIZER], lr)
    torch.testing.assert_close(phi.detach(), expected)
