"""Group lasso (``mask=group_lasso``): the penalty is the sum of the first layers' input-column
norms (of networks reading standardised inputs by default; weighted by the inputs' deviations under
``mask.scale=std``), it is a term of exactly the loss of the network it penalises, its subgradient
leaves a zero column at zero, and the relevance scores are the column norms over the largest."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.methods import masks as group_lasso
from absmask_rl.methods.masks import first_layer_weight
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
        torch.testing.assert_close(masks.loss_terms(loss)[loss].detach(), expected)
    critic = first_layer_weight(a.loss.qvalue_network_params)
    assert critic.shape[-2] == n + batch["action"].shape[-1]  # the action columns are not penalised


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_penalty_is_added_to_the_loss_of_the_network_it_penalises(algo):
    with_penalty, masks, batch = agent(algo)
    without, _, _ = agent(algo, lam=0.0)
    masks.on("before_critic", batch)  # the batch's deviations, as the update measures them
    expected = {loss: masks.loss_terms(loss)[loss].detach() for loss in ("actor", "critic")}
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
    masks.loss_terms("actor")["actor"].sum().backward()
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
    scores = masks.scores()[0]
    assert sorted(scores) == ["actor", "critic"] and list(masks.scores()[0]) == ["actor", "critic"]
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
        (["mask=group_lasso", "mask.lam=-1"], "mask.lam=-1 is invalid: must be a finite number >= 0"),
        (["mask=group_lasso", "mask.scale=max"], "mask.scale='max' is invalid: must be one of"),
    ],
)
def test_bad_group_lasso_values_are_one_clear_error(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose_config(overrides))


def test_the_weighted_penalty_and_scores_ignore_each_input_s_scale_and_the_unweighted_do_not():
    """Input ``j`` times ``c_j`` with its column over ``c_j`` is the same network: the penalty and
    the relevance scores weighted by the inputs' standard deviations do not change; unweighted
    (``mask.scale=none``) they do."""
    g = torch.Generator().manual_seed(0)
    k, b, n, out = 2, 64, 6, 8
    weight = torch.randn(k, n + 2, out, generator=g)  # + 2 action columns, never penalised
    obs = torch.randn(k, b, n, generator=g) * torch.tensor([0.05, 0.1, 1.0, 2.0, 5.0, 10.0])
    c = torch.rand(n, generator=g) * 20 + 0.05
    scaled_obs, scaled_weight = obs * c, weight.clone()
    scaled_weight[:, :n] /= c[:, None]
    sd, scaled_sd = group_lasso.input_scale(obs), group_lasso.input_scale(scaled_obs)
    torch.testing.assert_close(
        group_lasso.penalty(scaled_weight, n, LAMBDA, scaled_sd), group_lasso.penalty(weight, n, LAMBDA, sd)
    )
    torch.testing.assert_close(
        group_lasso.relevance(scaled_weight, n, scaled_sd), group_lasso.relevance(weight, n, sd)
    )
    stacked = torch.stack([weight, weight.flip(-1)])  # two Q nets
    scaled_stacked = torch.stack([scaled_weight, scaled_weight.flip(-1)])
    torch.testing.assert_close(
        group_lasso.relevance(scaled_stacked, n, scaled_sd), group_lasso.relevance(stacked, n, sd)
    )
    unweighted = group_lasso.penalty(scaled_weight, n, LAMBDA), group_lasso.penalty(weight, n, LAMBDA)
    assert not torch.allclose(*unweighted)
    assert not torch.allclose(group_lasso.relevance(scaled_weight, n), group_lasso.relevance(weight, n))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_an_update_weights_each_column_by_its_input_s_batch_deviation_per_seed(algo):
    a, method, batch = make_agent(
        algo, "group_lasso", seeds=(0, 1), overrides=[f"mask.lam={LAMBDA}", "mask.scale=std"]
    )
    a.update(batch.clone())
    sd = batch["observation"].std(dim=1, correction=0)
    torch.testing.assert_close(method.scale, sd)
    n = sd.shape[-1]
    weight = first_layer_weight(a.loss.actor_network_params).detach()
    norms = torch.linalg.vector_norm(weight[:, :n], dim=-1) * sd
    torch.testing.assert_close(method.scores()[0]["actor"], norms / norms.amax(-1, keepdim=True))
    torch.testing.assert_close(method.loss_terms("actor")["actor"].detach(), LAMBDA * norms.sum(-1))
    assert method.state_dict()["input_scale"][1:2].shape == (1, n)
    unscaled, plain, _ = make_agent(algo, "group_lasso", seeds=(0, 1), overrides=["mask.scale=none"])
    unscaled.update(batch.clone())
    assert plain.scale is None and plain.state_dict() == {}


def standardised(algo: str, seeds=(0, 1)):
    a, method, batch = agent(algo, seeds=seeds)
    assert method.config.scale == "standardised"  # the default
    return a, method, batch


def affine(batch, c: torch.Tensor, d: torch.Tensor):
    """``batch`` with every observation (and next observation) input ``j`` mapped to ``c_j x + d_j``."""
    out = batch.clone()
    for key in ("observation", ("next", "observation")):
        out.set(key, out.get(key) * c + d)
    return out


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_standardised_inputs_are_measured_on_the_first_batch_then_fixed_and_checkpointed(algo):
    a, method, batch = standardised(algo)
    assert method.scale is None and a.loss.actor_network_params is not None
    a.update(batch.clone())
    obs = batch["observation"]
    torch.testing.assert_close(method.inputs.mean, obs.mean(1))
    torch.testing.assert_close(method.inputs.sd, obs.std(1, correction=0))
    z = method.inputs.apply(obs)
    torch.testing.assert_close(z.mean(1), torch.zeros_like(z.mean(1)), atol=1e-5, rtol=0)
    first = method.inputs.mean.clone()
    a.update(affine(batch, 3.0, 1.0))  # another batch: the units stay the first one's
    torch.testing.assert_close(method.inputs.mean, first)
    n = obs.shape[-1]
    weight = first_layer_weight(a.loss.actor_network_params).detach()
    norms = torch.linalg.vector_norm(weight[:, :n], dim=-1)  # unweighted: the network reads z
    torch.testing.assert_close(method.scores()[0]["actor"], norms / norms.amax(-1, keepdim=True))
    torch.testing.assert_close(method.loss_terms("actor")["actor"].detach(), LAMBDA * norms.sum(-1))
    state = method.state_dict()
    assert state["input_mean"][1:2].shape == (1, n) and bool(state["input_measured"][1])
    _, fresh, _ = standardised(algo)
    fresh.load_state_dict(method.state_dict())
    assert fresh.measured and torch.equal(fresh.inputs.sd, method.inputs.sd)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_standardised_training_ignores_each_input_s_scale_and_offset_and_the_weighted_form_does_not(algo):
    """Input ``j`` as ``c_j x_j + d_j`` from the first update on: standardised, the networks see
    the same inputs, so the updates, the weights and the scores are those of the unscaled run;
    the weighted form (``mask.scale=std``) starts from the same weights on other inputs, so its
    scores differ."""
    g = torch.Generator().manual_seed(1)
    scores, weights = {}, {}
    for form in ("standardised", "std"):
        for name in ("plain", "scaled"):
            a, method, batch = make_agent(
                algo, "group_lasso", seeds=(0, 1), overrides=[f"mask.lam={LAMBDA}", f"mask.scale={form}"]
            )
            n = batch["observation"].shape[-1]
            if name == "scaled":
                c = torch.rand(n, generator=g) * 20 + 0.05
                d = torch.randn(n, generator=g) * 5
                batch = affine(batch, c, d)
            for _ in range(3):
                a.update(batch.clone())
            scores[form, name] = method.scores()[0]["critic"]
            weights[form, name] = first_layer_weight(a.loss.actor_network_params).detach().clone()
    same = {"atol": 1e-4, "rtol": 1e-3}
    torch.testing.assert_close(scores["standardised", "scaled"], scores["standardised", "plain"], **same)
    torch.testing.assert_close(weights["standardised", "scaled"], weights["standardised", "plain"], **same)
    assert not torch.allclose(scores["std", "scaled"], scores["std", "plain"], atol=1e-2)


def test_the_entry_points_flush_subnormal_floats_and_building_an_agent_does_not():
    """Shrunk columns pass through subnormal values, on which x86 kernels run 200x slower:
    ``absmask-run`` and ``absmask-evaluate`` flush them to zero
    (:func:`~absmask_rl.run.train.flush_subnormals`) before they build an agent; building one
    changes no process setting (a library user's process stays as it was)."""
    import ast

    from absmask_rl.run.seeding import derive_seeds
    from absmask_rl.run.train import build_agent, build_method, flush_subnormals
    from tests.algos.agents import reacher_env
    from tests.conftest import ROOT

    torch.set_flush_denormal(False)
    cfg = compose_config(["mask=group_lasso", "algo.hidden_sizes=[16,16]"])
    seeds = [derive_seeds(0)]
    env = reacher_env([0])
    try:
        build_agent(cfg, build_method(cfg, len(env.input_labels), seeds), env, seeds)
        assert (torch.tensor([1e-39]) * 0.5).item() != 0.0  # a subnormal survives the build
        flush_subnormals()
        assert (torch.tensor([1e-39]) * 0.5).item() == 0.0
    finally:
        torch.set_flush_denormal(True)  # as the suite's setup leaves it
        env.close()
    for module in ("run/cli.py", "report/evaluate.py"):  # absmask-run's and absmask-evaluate's
        calls = [
            node
            for node in ast.walk(ast.parse((ROOT / "absmask_rl" / module).read_text()))
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "flush_subnormals"
        ]
        assert calls, f"{module} does not call flush_subnormals()"
