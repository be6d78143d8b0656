"""Group lasso (``mask=group_lasso``): the penalty is the weighted sum of the first layers'
input-column norms, it is a term of exactly the loss of the network it penalises, its subgradient
leaves a zero column at zero, and the relevance scores are the scaled column norms."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.modules.group_lasso import first_layer_weight
from absmask_rl.run.config import ConfigError, validate
from tests.algos.agents import make_agent
from tests.conftest import compose_config

LAMBDA = 0.1


def agent(algo: str, lam: float = LAMBDA, seeds=(0, 1)):
    return make_agent(algo, "group_lasso", seeds=seeds, overrides=[f"mask.lam={lam}"])


def column_norm_sums(weight: torch.Tensor, n: int) -> torch.Tensor:
    """Per seed, the sum over inputs j < n of ||W[:, j]||_2, by a loop over seeds, nets and inputs
    (weights are stored ``[..., K, in, out]``: input ``j`` is row ``j``)."""
    nets = weight.reshape(-1, *weight.shape[-3:])
    return torch.stack(
        [
            sum(torch.sqrt((net[k, j] ** 2).sum()) for net in nets for j in range(n))
            for k in range(weight.shape[-3])
        ]
    )


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_penalty_is_lambda_times_the_sum_of_the_observation_column_norms(algo):
    a, masks, batch = agent(algo)
    n = batch["observation"].shape[-1]
    for loss, params in (("actor", a.loss.actor_network_params), ("critic", a.loss.qvalue_network_params)):
        expected = LAMBDA * column_norm_sums(first_layer_weight(params).detach(), n)
        torch.testing.assert_close(masks.penalty(loss).detach(), expected)
    critic = first_layer_weight(a.loss.qvalue_network_params)
    assert critic.shape[-2] == n + batch["action"].shape[-1]  # the action columns are not penalised


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_penalty_is_added_to_the_loss_of_the_network_it_penalises(algo):
    with_penalty, masks, batch = agent(algo)
    without, _, _ = agent(algo, lam=0.0)
    expected = {loss: masks.penalty(loss).detach() for loss in ("actor", "critic")}
    a = with_penalty.update(batch.clone())  # the same per-seed noise: both agents have the same seeds
    b = without.update(batch.clone())
    torch.testing.assert_close(a["loss_qvalue"] - b["loss_qvalue"], expected["critic"])
    if algo == "sac":  # TD3's first update does not step the actor
        torch.testing.assert_close(a["loss_actor"] - b["loss_actor"], expected["actor"])


def test_the_subgradient_shrinks_each_column_along_itself_and_leaves_a_zero_column_at_zero():
    a, masks, batch = agent("sac", seeds=(0,))
    weight = first_layer_weight(a.loss.actor_network_params)
    with torch.no_grad():
        weight[0, 3].zero_()
    weight.grad = None
    masks.penalty("actor").sum().backward()
    n = batch["observation"].shape[-1]
    grad = weight.grad[0]
    assert torch.equal(grad[3], torch.zeros_like(grad[3]))
    for j in (0, 5, n - 1):
        w = weight.detach()[0, j]
        torch.testing.assert_close(grad[j], LAMBDA * w / w.norm())


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_relevance_scores_are_the_column_norms_over_the_largest(algo):
    a, masks, batch = agent(algo)
    n = batch["observation"].shape[-1]
    scores = masks.alphas()
    assert sorted(scores) == ["actor", "critic"] and masks.names == ["actor", "critic"]
    actor = torch.linalg.vector_norm(first_layer_weight(a.loss.actor_network_params).detach()[:, :n], dim=-1)
    torch.testing.assert_close(scores["actor"], actor / actor.amax(-1, keepdim=True))
    critic = first_layer_weight(a.loss.qvalue_network_params).detach()[:, :, :n]
    norms = critic.pow(2).sum((0, -1)).sqrt()
    torch.testing.assert_close(scores["critic"], norms / norms.amax(-1, keepdim=True))
    assert all(s.shape == (2, n) and s.max() <= 1 and s.min() >= 0 for s in scores.values())


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo=ppo", "mask=group_lasso"], "mask='group_lasso' is invalid: is for SAC and TD3"),
        (["mask=group_lasso", "mask.lam=-1"], "mask.lam=-1 is invalid: must be a number >= 0"),
    ],
)
def test_bad_group_lasso_values_are_one_clear_error(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose_config(overrides))
