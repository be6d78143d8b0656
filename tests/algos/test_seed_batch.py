"""A seed batch is K independent experiments: no seed's data, gradient or clipping reaches
another, and each seed starts, and updates, as it would alone (real SACLoss and TD3Loss)."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.algos.agent import clip_grad_norm_per_seed
from absmask_rl.envs.env import distractor_transform
from absmask_rl.run.seeding import derive_seeds
from absmask_rl.run.train import build_envs
from tests.algos.agents import make_agent, seed_slice
from tests.conftest import compose_config

# TD3 with its default target-policy smoothing noise (drawn per seed) and clipping on.
OVERRIDES = {"sac": (), "td3": ("algo.max_grad_norm=10",)}


def flat_state(agent, k: int) -> dict[str, torch.Tensor]:
    """Every tensor of seed ``k``'s state: networks, targets, masks, log-alpha, optimizer moments."""
    out = {}

    def walk(prefix: str, value) -> None:
        if isinstance(value, torch.Tensor):
            out[prefix] = value
        elif isinstance(value, dict):
            for key, v in value.items():
                walk(f"{prefix}/{key}", v)

    walk("", agent.seed_state_dict(k))
    return out


def per_seed_grad_norms(agent, name: str) -> torch.Tensor:
    params = [p for g in agent.optimizers[name].param_groups for p in g["params"]]
    squares = [
        p.grad.pow(2).sum([i for i in range(p.ndim) if i != d])
        for p, d in zip(params, agent.seed_dims[name], strict=True)
    ]
    return torch.stack(squares).sum(0).sqrt()


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_perturbing_one_seeds_batch_leaves_the_other_seeds_untouched(algo):
    plain, _, batch = make_agent(algo, "critic", seeds=(0, 1, 2), overrides=OVERRIDES[algo])
    perturbed, _, same_batch = make_agent(algo, "critic", seeds=(0, 1, 2), overrides=OVERRIDES[algo])
    for k in range(3):
        for key, value in flat_state(plain, k).items():
            assert torch.equal(value, flat_state(perturbed, k)[key]), key
    assert torch.equal(batch["observation"], same_batch["observation"])
    bad = batch.clone()
    bad["next", "reward"][0] += 1000.0  # seed 0's data only: its gradients explode, and get clipped
    for _ in range(4):
        plain.update(batch.clone())
        perturbed.update(bad.clone())
    assert per_seed_grad_norms(perturbed, "critic")[0] == pytest.approx(10.0, rel=1e-3)  # clipped
    assert (per_seed_grad_norms(perturbed, "critic")[1:] < 10.0).all()  # not clipped
    for k in (1, 2):
        a, b = flat_state(plain, k), flat_state(perturbed, k)
        for key in a:
            assert torch.equal(a[key], b[key]), f"seed {k}: {key} changed"
    a, b = flat_state(plain, 0), flat_state(perturbed, 0)
    assert not torch.equal(a["/method/masks.critic.phi"], b["/method/masks.critic.phi"])


@pytest.mark.parametrize("algo", ["sac", "td3"])
@pytest.mark.parametrize("mode", ["none", "actor", "separate", "shared"])
def test_every_mask_mode_keeps_the_seeds_of_a_batch_apart(algo, mode):
    plain, _, batch = make_agent(algo, mode, seeds=(0, 1), overrides=OVERRIDES[algo])
    perturbed, _, _ = make_agent(algo, mode, seeds=(0, 1), overrides=OVERRIDES[algo])
    bad = batch.clone()
    bad["observation"][0] = torch.randn_like(bad["observation"][0])
    for _ in range(2):
        plain.update(batch.clone())
        perturbed.update(bad.clone())
    a, b = flat_state(plain, 1), flat_state(perturbed, 1)
    assert all(torch.equal(a[key], b[key]) for key in a)
    a, b = flat_state(plain, 0), flat_state(perturbed, 0)
    assert not all(torch.equal(a[key], b[key]) for key in a)


def test_per_seed_clipping_is_torchs_clipping_of_each_seed_alone():
    torch.manual_seed(0)
    params = [torch.randn(3, 4, 5, requires_grad=True), torch.randn(2, 3, 7, requires_grad=True)]
    seed_dims = [0, 1]
    grads = [torch.randn(3, 4, 5), torch.randn(2, 3, 7)]
    grads[0][0] *= 100.0
    grads[1][:, 0] *= 100.0  # seed 0 far above the norm, seeds 1 and 2 below it
    for p, g in zip(params, grads, strict=True):
        p.grad = g.clone()
    norms = clip_grad_norm_per_seed(params, seed_dims, max_norm=15.0)
    for k in range(3):
        alone = [g.narrow(d, k, 1).clone().requires_grad_() for g, d in zip(grads, seed_dims, strict=True)]
        for a in alone:
            a.grad = a.detach().clone()
        expected_norm = torch.nn.utils.clip_grad_norm_(alone, 15.0)
        torch.testing.assert_close(norms[k], expected_norm)
        for p, d, a in zip(params, seed_dims, alone, strict=True):
            torch.testing.assert_close(p.grad.narrow(d, k, 1), a.grad)
    assert norms[0] > 15.0 and (norms[1:] < 15.0).all()


# The baselines whose parameters or loss terms a batch must keep per seed.
METHODS = {
    "mlp": (),
    "layer_norm": ("algo.layer_norm=true",),
    "group_lasso": ("mask=group_lasso", "mask.lam=0.1"),
    "group_lasso_weighted": ("mask=group_lasso", "mask.lam=0.1", "mask.scale=std"),
    "deepmdp": ("mask=none", "aux=deepmdp"),  # SAC only
    "dbc": ("mask=none", "aux=dbc"),
}
PAIRS = [(a, m) for m in METHODS for a in ("sac", "td3") if a == "sac" or not m.endswith(("mdp", "dbc"))]


@pytest.mark.parametrize(("algo", "method"), PAIRS)
def test_a_seed_in_a_batch_starts_and_updates_as_it_would_alone(algo, method):
    overrides = (*OVERRIDES[algo], *METHODS[method])
    layer_norm = method == "layer_norm"
    batched, _, batch = make_agent(algo, "critic", seeds=(4, 5, 6), overrides=overrides)
    alone, _, _ = make_agent(algo, "critic", seeds=(5,), overrides=overrides)
    start_batched, start_alone = flat_state(batched, 1), flat_state(alone, 0)
    assert start_batched.keys() == start_alone.keys()
    for key, value in start_alone.items():  # bit-identical weights, targets, masks, entropy coefficient
        assert torch.equal(start_batched[key], value), key
    # Both agents made the same number of per-seed draws so far (a 64-step rollout): same noise next.
    assert torch.equal(batched.noise.generators[1].get_state(), alone.noise.generators[0].get_state())
    for _ in range(2):  # TD3: the second update also steps the actor and the targets
        batched.update(batch.clone())
        alone.update(seed_slice(batch, 1))
    after_batched, after_alone = flat_state(batched, 1), flat_state(alone, 0)
    moved = [k for k in start_alone if not torch.equal(after_alone[k], start_alone[k])]
    assert any("actor_network_params" in k for k in moved) and any("qvalue" in k for k in moved)
    networks = [k for k in moved if "/method/" not in k]  # the actor's and critics' (not the latent models')
    assert any(".norms." in k for k in networks) == layer_norm  # the LayerNorms' affine pairs train
    assert any("/method/encoder.net" in k for k in moved) == (method in ("deepmdp", "dbc"))
    # atol: Adam turns a rounding difference of a near-zero gradient into up to ~1e-5 of a weight
    # (seen on 1 or 2 of the encoder's 65536: 1.6e-5 on an Intel AVX-512 CPU, under 1e-5 on an AMD
    # AVX2 one); another seed's gradient would move every weight by ~lr = 1e-3, ten times atol.
    for key, value in after_alone.items():
        torch.testing.assert_close(after_batched[key], value, rtol=1e-5, atol=1e-4, msg=key)


def test_a_seed_in_a_batch_is_evaluated_on_its_own_evaluation_distractors():
    cfg = compose_config(["eval.episodes=3"])
    batch_seeds, alone_seeds = [derive_seeds(s) for s in (7, 8)], [derive_seeds(8)]
    _, batch_eval = build_envs(cfg, batch_seeds, [s.generator("eval_distractors") for s in batch_seeds])
    _, alone_eval = build_envs(cfg, alone_seeds, [s.generator("eval_distractors") for s in alone_seeds])
    assert batch_eval.batch_size == (6,) and alone_eval.batch_size == (3,)
    ours, theirs = (
        distractor_transform(batch_eval).parameters_[1],
        distractor_transform(alone_eval).parameters_[0],
    )
    torch.testing.assert_close(ours["weight"], theirs["weight"])
    torch.testing.assert_close(ours["mean"], theirs["mean"])
    assert not torch.allclose(ours["weight"], distractor_transform(batch_eval).parameters_[0]["weight"])
    torch.testing.assert_close(batch_eval.reset()["observation"][3:], alone_eval.reset()["observation"])
