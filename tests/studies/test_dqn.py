"""Study B's agents: seed-batched Q-networks trained through TorchRL's real ``DQNLoss``."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.modules.mask import InputMask
from absmask_rl.studies.common import generators
from absmask_rl.studies.toy_mdp import (
    DQNSettings,
    RandMDP,
    SeedBatchedQNet,
    SeedDistractors,
    SeedReplay,
    evaluation_q,
    make_loss,
    train_dqn,
)

TINY = DQNSettings(episodes=12, batch_size=16, buffer_size=64, target_update_episodes=3)


def _qnet(seeds: list[int], n_inputs: int, mask: bool = False, temperature: float = 1.0) -> SeedBatchedQNet:
    return SeedBatchedQNet(
        n_inputs, 2, (10, 10), generators(seeds, "weights"), mask=mask, temperature=temperature
    )


def test_batched_qnet_equals_each_seeds_own_mlp() -> None:
    net = _qnet([0, 1, 2], 4, mask=True, temperature=2.0)
    with torch.no_grad():
        net.mask.phi.copy_(torch.randn(3, 4))
    x = torch.randn(3, 5, 4)
    out = net(x)
    for k in range(3):
        h = x[k] * torch.sigmoid(2.0 * net.mask.phi[k])
        for i, layer in enumerate(net.mlp.layers):
            h = h @ layer.weight[k] + layer.bias[k, 0]
            h = torch.relu(h) if i < 2 else h
        torch.testing.assert_close(out[k], h)
    assert isinstance(net.mask, InputMask)
    torch.testing.assert_close(net.alpha(), torch.sigmoid(2.0 * net.mask.phi))


def test_seed_networks_start_independent_and_share_no_gradient() -> None:
    net = _qnet([0, 1], 3)
    first = net.mlp.layers[0].weight
    assert not torch.equal(first[0], first[1])
    bound = 1 / 3**0.5
    assert first.abs().max() <= bound
    net(torch.randn(2, 8, 3))[0].sum().backward()  # a loss of seed 0 only
    assert first.grad[1].abs().sum() == 0 and first.grad[0].abs().sum() > 0


def _sample(terminated: bool) -> tuple[SeedBatchedQNet, torch.Tensor, dict]:
    net = _qnet([0, 1], 3)
    replay = SeedReplay(2, 8, 3)
    g = torch.Generator().manual_seed(0)
    for _ in range(8):
        replay.add(
            torch.randn(2, 3, generator=g),
            torch.randint(0, 2, (2,), generator=g),
            torch.rand(2, generator=g),
            torch.randn(2, 3, generator=g),
            done=True,
            terminated=terminated,
        )
    return net, replay.sample(torch.randint(0, 8, (2, 5), generator=g))


@pytest.mark.parametrize("terminated", [False, True])
def test_dqn_loss_bootstraps_through_truncation_only(terminated: bool) -> None:
    net, td = _sample(terminated)
    loss = make_loss(net, gamma=0.9)(td.clone())["loss"]
    assert loss.shape == (2, 5)
    with torch.no_grad():
        pred = net(td["observation"]).gather(-1, td["action"].unsqueeze(-1)).squeeze(-1)
        bootstrap = 0.0 if terminated else 0.9 * net(td["next", "observation"]).max(-1).values
        target = td["next", "reward"].squeeze(-1) + bootstrap
    torch.testing.assert_close(loss, (pred - target) ** 2)


@pytest.mark.parametrize("variant", ["oracle", "full", "mask"])
def test_short_dqn_run_of_each_variant_trains_through_dqn_loss(variant: str) -> None:
    seeds = [0, 1]
    distractors = None if variant == "oracle" else SeedDistractors.sample(seeds, 3, 2)
    net = _qnet(seeds, 1 if variant == "oracle" else 6, mask=variant == "mask")
    before = [p.detach().clone() for p in net.parameters()]
    log = train_dqn(net, RandMDP.generate(0), seeds, TINY, distractors, (3, 2))
    assert log["return"].shape == (12, 2) and log["td_loss"].shape == (12, 2)
    assert torch.isfinite(log["td_loss"][-1]).all()
    assert all(not torch.equal(b, p) for b, p in zip(before, net.parameters(), strict=True))
    if variant == "mask":
        assert not torch.allclose(net.alpha(), torch.full_like(net.alpha(), 0.5))
    q = evaluation_q(
        net, torch.linspace(0, 1, 20), None if distractors is None else distractors.at_evaluation()
    )
    assert q.shape == (2, 20, 2) and torch.isfinite(q).all()


def test_a_seed_is_the_same_experiment_alone_or_in_a_batch() -> None:
    mdp = RandMDP.generate(0)
    results = []
    for seeds in ([4], [3, 4]):
        distractors = SeedDistractors.sample(seeds, 3, 2)
        net = _qnet(seeds, 6, mask=True)
        log = train_dqn(net, mdp, seeds, TINY, distractors, (3, 2))
        q = evaluation_q(net, torch.linspace(0, 1, 5), distractors.at_evaluation())
        results.append((q[-1], log["td_loss"][:, -1], net.alpha()[-1]))
    for alone, batched in zip(*results, strict=True):
        torch.testing.assert_close(alone, batched, rtol=1e-4, atol=1e-5, equal_nan=True)


def test_distractors_follow_the_foundation_ranges_and_formulas() -> None:
    d = SeedDistractors.sample([0, 1, 2], 10, 10)
    assert d.weight.shape == (3, 10) and (d.weight >= 0).all() and (d.weight <= 0.5).all()
    assert (d.bias >= 1).all() and (d.bias <= 2).all() and (d.mean >= 1).all() and (d.mean <= 2).all()
    assert not torch.equal(d.bias[0], d.bias[1])
    action = torch.tensor([0, 1, 1])
    x = d.after_step(action, torch.full((3, 10), 0.5))
    torch.testing.assert_close(x[:, :10], d.bias + d.weight * action[:, None])
    torch.testing.assert_close(x[:, 10:], d.mean)  # u = 0.5 is the midpoint of U(mu - 1, mu + 1)
    torch.testing.assert_close(d.at_evaluation(), torch.cat([d.bias, d.mean], -1))
    fresh = SeedDistractors.sample([0, 1, 2], 10, 10, stream="reference_eval")
    assert not torch.equal(fresh.bias, d.bias)


@pytest.mark.parametrize("time_limit_terminal", [False, True])
def test_time_limit_is_stored_as_truncation_unless_asked_otherwise(time_limit_terminal: bool) -> None:
    seeds = [0, 1]
    settings = DQNSettings(episodes=3, batch_size=8, buffer_size=64, time_limit_terminal=time_limit_terminal)
    replay = SeedReplay(2, 64, 1)
    train_dqn(_qnet(seeds, 1), RandMDP.generate(0), seeds, settings, None, (0, 0), replay=replay)
    assert replay.size == 30
    done = replay.storage["next", "done"][:, :30, 0]
    expected_done = torch.zeros(30, dtype=torch.bool)
    expected_done[9::10] = True
    assert torch.equal(done, expected_done.expand(2, -1))
    assert torch.equal(
        replay.storage["next", "terminated"][:, :30, 0],
        done if time_limit_terminal else torch.zeros_like(done),
    )
    # Transitions chain: the next observation of a step is the observation of the following step.
    torch.testing.assert_close(
        replay.storage["next", "observation"][:, :8], replay.storage["observation"][:, 1:9]
    )
    torch.testing.assert_close(
        replay.storage["next", "reward"][:, :30, 0], replay.storage["observation"][:, :30, 0]
    )  # r(s, a) = s


def test_evaluation_inputs_use_training_constants_by_default() -> None:
    from absmask_rl.studies.toy_mdp import evaluation_distractors

    seeds = [0, 1]
    training = SeedDistractors.sample(seeds, 3, 2)
    default = evaluation_distractors(training, seeds, reference=False)
    torch.testing.assert_close(default, torch.cat([training.bias, training.mean], -1))
    fresh = evaluation_distractors(training, seeds, reference=True)
    assert fresh.shape == default.shape and not torch.allclose(fresh, default)
    assert (fresh >= 1).all() and (fresh <= 2).all()
