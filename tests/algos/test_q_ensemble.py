"""The Q ensemble runs as one batched call (algos/q_ensemble.py), never under ``vmap``, and trains
exactly as TorchRL's own ``vmap`` evaluation of the same ensemble (real SACLoss and TD3Loss)."""

from __future__ import annotations

import pytest
import torch
from torchrl.objectives import SACLoss, TD3Loss

from absmask_rl.modules.networks import SeedBatchedMLP
from tests.algos.agents import make_agent
from tests.algos.test_seed_batch import flat_state

TORCHRL_LOSS = {"sac": SACLoss, "td3": TD3Loss}
# TD3's target-policy smoothing noise is drawn from the global generator, reseeded before each
# update below, so both agents draw the same noise.
CASES = [
    ("sac", "critic", ()),
    ("sac", "separate", ("algo.layer_norm=true",)),
    ("sac", "group_lasso", ()),
    ("sac", "madi", ()),
    ("td3", "critic", ()),
    ("td3", "shared", ("algo.layer_norm=true",)),
    ("td3", "group_lasso", ()),
]


def torchrl_vmap_twin(algo: str, mode: str, overrides) -> tuple:
    """The same agent twice: one as built (batched ensemble), one evaluating its Q ensemble through
    TorchRL's own ``vmap`` functions (the parent loss's ``_make_vmap``)."""
    batched, _, batch = make_agent(algo, mode, seeds=(0, 1, 2), overrides=overrides)
    reference, _, _ = make_agent(algo, mode, seeds=(0, 1, 2), overrides=overrides)
    TORCHRL_LOSS[algo]._make_vmap(reference.loss)
    return batched, reference, batch


def assert_same_training(batched, reference, batch, updates: int, rtol: float, atol: float = 1e-6) -> None:
    for i in range(updates):
        torch.manual_seed(i)
        mine = batched.update(batch.clone())
        torch.manual_seed(i)
        theirs = reference.update(batch.clone())
        for key in theirs.keys():
            torch.testing.assert_close(mine[key], theirs[key], rtol=rtol, atol=atol, msg=f"{key} at {i}")
    for k in range(3):
        expected = flat_state(reference, k)
        for key, value in flat_state(batched, k).items():
            torch.testing.assert_close(value, expected[key], rtol=rtol, atol=atol, msg=key)


@pytest.mark.parametrize(("algo", "mode", "overrides"), CASES)
def test_the_batched_ensemble_trains_as_torchrls_vmap_does(algo, mode, overrides):
    batched, reference, batch = torchrl_vmap_twin(algo, mode, overrides)
    assert_same_training(batched, reference, batch, updates=20, rtol=1e-5)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_batched_ensemble_in_bf16_trains_as_torchrls_vmap_does_within_bf16_tolerance(algo):
    # bf16 rounds differently in one baddbmm than in vmap's product plus bias add: bf16's own
    # tolerance (its 8-bit mantissa, ~0.4 % per op) over a few updates; a weight whose gradient
    # is near zero may move by up to Adam's whole step (lr 3e-4) a different way at each update.
    batched, reference, batch = torchrl_vmap_twin(algo, "critic", ("precision=bf16",))
    assert_same_training(batched, reference, batch, updates=5, rtol=0.05, atol=2e-3)


@pytest.mark.parametrize("aux", ["deepmdp", "dbc"])
def test_the_batched_ensemble_behind_a_latent_encoder_trains_as_torchrls_vmap_does(aux):
    # DBC's bisimulation target amplifies float rounding over many updates (the two agents agree to
    # an ulp after one update and drift apart after ~15); the first updates must agree.
    batched, reference, batch = torchrl_vmap_twin("sac", "none", (f"aux={aux}",))
    assert_same_training(batched, reference, batch, updates=5, rtol=1e-5)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_no_q_net_runs_under_vmap(algo):
    agent, _, batch = make_agent(algo, "critic", seeds=(0, 1))
    seen = []

    def record(module, args):
        weight = module.layers[0].weight
        seen.append((weight.ndim, torch._C._functorch.is_batchedtensor(weight)))

    q_mlps = [m for m in agent.loss.qvalue_network.modules() if isinstance(m, SeedBatchedMLP)]
    handle = q_mlps[0].register_forward_pre_hook(record)
    try:
        agent.update(batch.clone())
        agent.update(batch.clone())  # TD3: a critic update, then a critic and an actor update
    finally:
        handle.remove()
    # Target, current and actor-loss evaluations, each of all Q nets at once: [num_q, K, in, out].
    assert len(seen) == {"sac": 6, "td3": 5}[algo]
    assert all(ndim == 4 and not batched for ndim, batched in seen)


def test_td3_inputs_that_differ_per_q_net_fall_back_to_torchrls_vmap():
    """TD3Loss's ``00`` function takes one input per Q net; an expanded one is evaluated once, any
    other goes through TorchRL's own ``vmap``: both give TorchRL's values."""
    batched, reference, batch = torchrl_vmap_twin("td3", "critic", ())
    td = batch.select("observation", "action")
    per_q = torch.stack([td, td.apply(lambda x: x + 0.5)])  # two different inputs
    expanded = td.expand(2, *td.batch_size)
    for inputs in (per_q, expanded):
        mine = batched.loss._vmap_qvalue_network00(inputs, batched.loss.qvalue_network_params)
        theirs = reference.loss._vmap_qvalue_network00(inputs, reference.loss.qvalue_network_params)
        torch.testing.assert_close(mine["state_action_value"], theirs["state_action_value"])
