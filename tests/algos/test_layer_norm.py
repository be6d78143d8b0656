"""``algo.layer_norm=true``: a LayerNorm after every hidden layer of every seed's actor and
critics (SAC and TD3), the stronger "full" baseline; PPO refuses it."""

from __future__ import annotations

import pytest
import torch

from absmask_rl.modules.networks import SeedBatchedMLP
from absmask_rl.run.config import ConfigError, validate
from tests.algos.agents import make_agent
from tests.conftest import compose_config


def mlps(agent) -> list[SeedBatchedMLP]:
    modules = [*agent.loss.actor_network.modules(), *agent.loss.qvalue_network.modules()]
    return [m for m in modules if isinstance(m, SeedBatchedMLP)]


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_every_hidden_layer_of_every_seeds_networks_is_normalised(algo):
    agent, _, _ = make_agent(algo, "critic", seeds=(0, 1), overrides=["algo.layer_norm=true"])
    nets = mlps(agent)
    assert len(nets) == 2  # the actor, and the critic TorchRL's loss stacks its Q nets into
    for net in nets:
        assert len(net.norms) == len(net.layers) - 1 == 2
        assert all(n.weight.shape[-3:] == (2, 1, 32) for n in net.norms)
    plain, _, _ = make_agent(algo, "critic", seeds=(0, 1))
    assert all(len(net.norms) == 0 for net in mlps(plain))


def test_a_layer_norm_mlp_ignores_the_scale_of_its_first_layer():
    """What normalising after each hidden layer means: scaling a hidden layer's weights and bias
    changes nothing downstream (and does, without the LayerNorms)."""
    for layer_norm in (True, False):
        g = [torch.Generator().manual_seed(s) for s in (0, 1)]
        net = SeedBatchedMLP(5, 3, [8, 8], torch.nn.ReLU, g, layer_norm=layer_norm)
        x = torch.randn(2, 4, 5)
        before = net(x)
        with torch.no_grad():
            net.layers[0].weight.mul_(7.0)
            net.layers[0].bias.mul_(7.0)
        same = torch.allclose(net(x), before, atol=1e-3)  # up to LayerNorm's eps
        assert same == layer_norm


def test_ppo_refuses_layer_norm_in_one_line():
    with pytest.raises(ConfigError, match="algo.layer_norm=True is invalid: is for SAC and TD3"):
        validate(compose_config(["algo=ppo", "algo.layer_norm=true"]))
