"""DeepMDP and DBC (``aux=deepmdp|dbc``, SAC): each auxiliary loss equals a direct computation, the
encoder is trained by the critic and the auxiliary losses only, the target critic reads the
Polyak-averaged encoder, and a checkpointed agent continues exactly."""

from __future__ import annotations

import math

import pytest
import torch
from torch.distributions import Normal

from absmask_rl.methods.latent import CRITIC_LATENT_KEY, bisimulation, reward_mse, transition_nll
from absmask_rl.run.config import ConfigError, validate
from tests.algos.agents import make_agent
from tests.conftest import compose_config

GAMMA = 0.99


def agent(aux: str, seeds=(0, 1)):
    return make_agent("sac", "none", seeds=seeds, overrides=[f"aux={aux}"])


def test_the_transition_loss_is_the_gaussian_negative_log_likelihood():
    g = torch.Generator().manual_seed(0)
    mu, z_next = torch.randn(2, 5, 3, generator=g), torch.randn(2, 5, 3, generator=g)
    sigma = torch.rand(2, 5, 3, generator=g) + 0.1
    nll = -Normal(mu, sigma).log_prob(z_next).mean((-2, -1)) - 0.5 * math.log(2 * math.pi)
    torch.testing.assert_close(transition_nll(mu, sigma, z_next), nll)
    r, r_hat = torch.randn(2, 5, 1, generator=g), torch.randn(2, 5, 1, generator=g)
    torch.testing.assert_close(
        reward_mse(r_hat, r), torch.stack([((r_hat[k] - r[k]) ** 2).mean() for k in range(2)])
    )


def test_the_bisimulation_loss_is_dbcs_formula_pair_by_pair():
    g = torch.Generator().manual_seed(1)
    k, b, d = 2, 6, 4
    z, mu = torch.randn(k, b, d, generator=g), torch.randn(k, b, d, generator=g)
    sigma, r = torch.rand(k, b, d, generator=g) + 0.1, torch.randn(k, b, 1, generator=g)
    perm = torch.stack([torch.randperm(b, generator=g) for _ in range(k)])
    expected = []
    for s in range(k):
        terms = []
        for i in range(b):
            j = perm[s, i]
            w2 = math.sqrt(((mu[s, i] - mu[s, j]) ** 2).sum() + ((sigma[s, i] - sigma[s, j]) ** 2).sum())
            target = abs(r[s, i, 0] - r[s, j, 0]) + GAMMA * w2
            terms.append(((z[s, i] - z[s, j]).abs().sum() - target) ** 2)
        expected.append(torch.stack(terms).mean())
    torch.testing.assert_close(bisimulation(z, r, mu, sigma, perm, GAMMA), torch.stack(expected))


@pytest.mark.parametrize("aux", ["deepmdp", "dbc"])
def test_the_agents_auxiliary_loss_is_its_terms_on_the_encoded_batch(aux):
    a, _, batch = agent(aux)
    losses = a.losses(batch.clone())
    expected = losses["transition"] + losses["reward"]
    if aux == "dbc":
        assert a.method.config.bisim_coef == 5.0  # the default (the tuning grid's choice)
        expected = expected + 5.0 * losses["bisim"]
    else:
        assert "bisim" not in losses
    torch.testing.assert_close(losses["aux"], expected)
    with torch.no_grad():  # the reward model's error, recomputed from the batch
        z = a.method.encoder(batch["observation"])
        r_hat = a.method.models.reward(z, batch["action"])
    torch.testing.assert_close(losses["reward"], reward_mse(r_hat, batch["next", "reward"]))


@pytest.mark.parametrize("aux", ["deepmdp", "dbc"])
def test_the_encoder_gets_gradients_from_the_critic_and_auxiliary_losses_only(aux):
    a, _, batch = agent(aux)
    encoder = list(a.method.encoder.net.parameters())
    models = list(a.method.models.parameters())

    def grads(term: str) -> tuple[bool, bool]:
        losses = a.losses(batch.clone())
        for p in encoder + models:
            p.grad = None
        losses[term].sum().backward()
        reached = [p.grad is not None and p.grad.abs().sum() > 0 for p in encoder]
        return any(reached), any(p.grad is not None and p.grad.abs().sum() > 0 for p in models)

    assert grads("critic") == (True, False)
    assert grads("aux") == (True, True)
    assert grads("actor") == (False, False)
    assert grads("alpha") == (False, False)
    assert all(p.grad is None for p in a.method.encoder.target.parameters())


def test_the_target_critic_reads_the_polyak_averaged_encoder():
    a, _, batch = agent("dbc")
    target_before = [p.clone() for p in a.method.encoder.target.parameters()]
    a.update(batch.clone())
    tau = a.method.encoder.tau
    for before, online, target in zip(
        target_before, a.method.encoder.net.parameters(), a.method.encoder.target.parameters(), strict=True
    ):
        torch.testing.assert_close(target, (1 - tau) * before + tau * online.detach())
    encoded = batch.clone()
    a.method.encoder.encode(encoded)
    with torch.no_grad():
        torch.testing.assert_close(
            encoded["next", CRITIC_LATENT_KEY], a.method.encoder.target(batch["next", "observation"])
        )
        assert not torch.allclose(
            encoded["next", CRITIC_LATENT_KEY], a.method.encoder(batch["next", "observation"])
        )


def test_the_relevance_score_is_the_encoders_first_layer_column_norms():
    a, masks, batch = agent("deepmdp")
    assert list(masks.scores()[0]) == ["encoder"]
    w = a.method.encoder.net.layers[0].weight.detach()  # [K, in, hidden]: input j is row j
    norms = w.pow(2).sum(-1).sqrt()
    torch.testing.assert_close(masks.scores()[0]["encoder"], norms / norms.amax(-1, keepdim=True))


def test_a_checkpointed_agent_continues_exactly():
    a, _, batch = agent("dbc")
    a.update(batch.clone())  # Adam's moments and the target encoder have moved
    b, _, _ = agent("dbc", seeds=(7, 8))  # other weights, then the checkpoint of a
    b.load_seed_state_dicts([a.seed_state_dict(k) for k in range(2)])
    for gen_b, gen_a in zip(b.noise.generators, a.noise.generators, strict=True):
        gen_b.set_state(gen_a.get_state())
    for _ in range(2):
        out_a, out_b = a.update(batch.clone()), b.update(batch.clone())
        for key in out_a.keys():
            torch.testing.assert_close(out_a[key], out_b[key], rtol=0, atol=0, msg=key)
    for (key, x), y in zip(a.loss.state_dict().items(), b.loss.state_dict().values(), strict=True):
        assert torch.equal(x, y), key


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo=td3", "mask=none", "aux=dbc"], "aux='dbc' is invalid: is for SAC"),
        (["mask=critic", "aux=deepmdp"], "aux='deepmdp' is invalid: brings its own encoder"),
        (["mask=none", "aux=dbc", "aux.latent_dim=0"], "aux.latent_dim=0 is invalid"),
        (
            ["mask=none", "aux=dbc", "aux.bisim_coef=-1"],
            "aux.bisim_coef=-1 is invalid: must be a finite number >= 0",
        ),
        (["mask=none", "aux=dbc", "aux.encoder_tau=2"], "aux.encoder_tau=2 is invalid: must be in"),
    ],
)
def test_bad_aux_values_are_one_clear_error(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("(", "\\(")):
        validate(compose_config(overrides))
