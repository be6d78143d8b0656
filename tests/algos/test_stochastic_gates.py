"""``mask=stg``: stochastic gates (Yamada et al. 2020) routed as the input mask, their penalty
added to the loss that trains them (SAC and TD3); deterministic when acting and evaluating."""

from __future__ import annotations

import pytest
import torch
from scipy.stats import norm

from absmask_rl.modules.mask import MaskedInput, StochasticGates
from absmask_rl.modules.networks import SeedNoise
from absmask_rl.run.config import ConfigError, validate
from tests.algos.agents import make_agent
from tests.conftest import compose_config


def gates(mu: list[list[float]], sigma: float = 0.5, weight: float = 0.1) -> StochasticGates:
    m = StochasticGates(len(mu[0]), sigma, weight, n_seeds=len(mu))
    with torch.no_grad():
        m.phi.copy_(torch.tensor(mu))
    return m


def test_the_penalty_is_the_expected_number_of_open_gates():
    mu = [[-1.0, 0.0, 0.3], [0.5, -0.2, -3.0]]
    expected = [0.1 * sum(norm.cdf((m + 0.5) / 0.5) for m in row) for row in mu]
    torch.testing.assert_close(gates(mu).penalty(), torch.tensor(expected, dtype=torch.float32))


def test_gates_are_deterministic_unless_sampled_and_alpha_is_clamp_mu_plus_half():
    m = gates([[-0.7, 0.2, 0.9]])
    torch.testing.assert_close(m.alpha(), torch.tensor([[0.0, 0.7, 1.0]]))
    assert torch.equal(m.gates(), m.alpha())
    m.noise = torch.tensor([[1.0, -1.0, 0.0]])
    torch.testing.assert_close(m.gates(), torch.tensor([[0.3, 0.2, 1.0]]))  # clamp(mu + 0.5 eps + 0.5)


def test_a_gate_far_below_zero_closes_its_inputs_gradient_path():
    sigma = 0.5
    m = gates([[-0.5 - 3 * sigma - 0.1, 0.0]], sigma)
    m.noise = torch.randn(1, 2, generator=torch.Generator().manual_seed(0)).clamp(-3, 3)
    x = torch.randn(1, 8, 2, requires_grad=True)
    MaskedInput(m, detach=False).apply(x).sum().backward()
    assert torch.all(x.grad[..., 0] == 0)
    sampled = torch.clamp(m.phi[0, 1] + sigma * m.noise[0, 1] + 0.5, 0, 1).detach()
    assert 0 < sampled < 1 and sampled != 0.5  # the sampled gate, not alpha, reaches the network
    torch.testing.assert_close(x.grad[..., 1], sampled.expand(1, 8))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_an_update_samples_the_gates_from_each_seeds_stream_and_evaluation_does_not(algo):
    agent, masks, batch = make_agent(algo, "critic", seeds=(0, 1), overrides=["mask=stg"])
    stg = masks.masks["critic"]
    assert isinstance(stg, StochasticGates)
    obs = batch[:, :5].select("observation").clone()
    first, again = agent.actor(obs.clone())["action"], agent.actor(obs.clone())["action"]
    assert torch.equal(first, again)  # evaluation: eps = 0
    before = [g.get_state() for g in agent.noise.generators]
    seen = []
    original = SeedNoise.normal

    def spy(self, shape, dtype, device):
        out = original(self, shape, dtype, device)
        if tuple(shape) == tuple(stg.phi.shape):
            seen.append(out)
        return out

    SeedNoise.normal = spy
    try:
        agent.update(batch.clone())
    finally:
        SeedNoise.normal = original
    assert seen and stg.noise is None  # drawn for the update, cleared after it
    assert any(not torch.equal(g.get_state(), b) for g, b in zip(agent.noise.generators, before, strict=True))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo=ppo", "mask=stg"], "mask.gate='stg' is invalid: is for SAC and TD3"),
        (["mask=stg", "mask.lam=-1"], "mask.lam=-1 is invalid: must be a finite number >= 0"),
        (["mask=stg", "mask.sigma=0"], "mask.sigma=0 is invalid"),
        (["mask=stg", "mask.mode=none"], "mask.routing is not a key of mask=none"),
        (["mask=stg", "mask.routing=both"], "mask.routing='both' is invalid: must be one of ('critic', "),
        (
            ["mask=critic", "+mask.gate=stg"],
            "mask.gate='stg' is invalid for mask=critic: stochastic gates are mask=stg",
        ),
        (["mask=stg", "mask.gate=sigmoid"], "mask.gate='sigmoid' is invalid for mask=stg"),
        (["mask=actor", "+mask.routing=critic"], "mask.routing='critic' is invalid: is for mask=stg"),
        (["+mask.lam=0.1"], "mask.lam=0.1 is invalid: is for mask=stg (stochastic gates); mask=critic would"),
        (["mask=shared", "+mask.sigma=0.2"], "mask.sigma=0.2 is invalid: is for mask=stg"),
    ],
)
def test_bad_stg_values_are_one_clear_error(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("(", "\\(").replace(")", "\\)")):
        validate(compose_config(overrides))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_penalty_is_added_to_the_loss_that_trains_the_gates(algo):
    with_penalty, masks, batch = make_agent(
        algo, "critic", seeds=(0, 1), overrides=["mask=stg", "mask.lam=0.1"]
    )
    without, _, _ = make_agent(algo, "critic", seeds=(0, 1), overrides=["mask=stg", "mask.lam=0"])
    n = masks.masks["critic"].phi.shape[-1]
    torch.manual_seed(0)  # TD3's target smoothing noise: the global generator
    a = with_penalty.update(batch.clone())
    torch.manual_seed(0)
    b = without.update(batch.clone())
    expected = torch.full((2,), 0.1 * n * norm.cdf(1.0), dtype=torch.float32)  # mu = 0: Phi(0.5 / 0.5)
    torch.testing.assert_close(a["loss_qvalue"] - b["loss_qvalue"], expected)


def test_stochastic_gates_have_an_identity_of_their_own():
    """``mask=stg`` is filed and labelled as ``stg`` (``STG-<routing>``), never under the sigmoid
    mask of its routing, while its gates keep the routing's names."""
    from absmask_rl.report.results import variant_label

    for routing, label in ((None, "STG-C"), ("separate", "STG-AC")):
        overrides = ["mask=stg", *([f"mask.routing={routing}"] if routing else [])]
        cfg = compose_config(overrides)
        assert cfg.mask.mode == "stg" and variant_label(cfg) == label
    _, method, _ = make_agent("sac", "critic", overrides=["mask=stg", "mask.routing=separate"])
    assert sorted(method.masks) == ["actor", "critic"]
