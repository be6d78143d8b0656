"""Actor and critic factories: seed-batched MLPs with the input mask prepended (§4, Appendix C).

Each factory returns plain TorchRL/tensordict types (``ProbabilisticActor``,
``TensorDictSequential``) so TorchRL's losses consume them directly. The MLPs are
:class:`SeedBatchedMLP`: one independent network per seed of the batch, initialised from that
seed's own generator (``generators``, one per seed, consumed in construction order: actor, then
each Q net). When a mask view is given it is the first module of the sequence and the MLP reads
its output key; the action input of a critic is never masked.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from omegaconf import DictConfig
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor, TanhModule

from absmask_rl.modules.options import ACTIVATIONS as ACTIVATION_NAMES
from absmask_rl.modules.seed_batched import SeedBatchedMLP
from absmask_rl.modules.seed_noise import NOISE_KEY, SeedTanhNormal

ACTIVATIONS: dict[str, type[nn.Module]] = dict(zip(ACTIVATION_NAMES, (nn.ReLU, nn.Tanh), strict=True))


def activation_class(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {name!r}")
    return ACTIVATIONS[name]


def prepend(mask: TensorDictModuleBase | None, *modules: TensorDictModule) -> TensorDictSequential:
    """``TensorDictSequential(mask, *modules)``, or of ``modules`` alone without a mask."""
    return TensorDictSequential(*([mask] if mask is not None else []), *modules)


def make_gaussian_actor(
    obs_dim: int,
    action_spec: TensorSpec,
    hidden_sizes: Sequence[int],
    activation: str,
    in_key: str,
    mask: TensorDictModuleBase | None,
    generators: Sequence[torch.Generator],
    device: str = "cpu",
    layer_norm: bool = False,
) -> ProbabilisticActor:
    """SAC's tanh-Gaussian policy: ``MLP -> (loc, scale)`` on ``in_key``; its sample is
    ``tanh(loc + scale * noise)`` scaled to the bounds, with ``noise`` read from the tensordict
    (see :class:`SeedTanhNormal`)."""
    action_dim = action_spec.shape[-1]
    net = SeedBatchedMLP(
        obs_dim, 2 * action_dim, hidden_sizes, activation_class(activation), generators, device, layer_norm
    )
    params = TensorDictModule(
        nn.Sequential(net, NormalParamExtractor()), in_keys=[in_key], out_keys=["loc", "scale"]
    )
    return ProbabilisticActor(
        prepend(mask, params),
        in_keys=["loc", "scale", NOISE_KEY],
        spec=action_spec,
        distribution_class=SeedTanhNormal,
        distribution_kwargs={
            "low": action_spec.space.low.to(device),
            "high": action_spec.space.high.to(device),
        },
        return_log_prob=False,
        default_interaction_type="random",
    )


def deterministic_tanh_actor(actor: ProbabilisticActor, action_spec: TensorSpec) -> TensorDictSequential:
    """The deterministic policy of a tanh-Gaussian ``actor``, ``tanh(loc)`` scaled to the bounds
    (what its distribution's deterministic sample is), without building a distribution at every
    step: the evaluation policy. Shares ``actor``'s modules, hence its live parameters and mask."""
    return TensorDictSequential(
        actor[0], TanhModule(in_keys=["loc"], out_keys=["action"], spec=action_spec, clamp=True)
    )


def make_q_networks(
    obs_dim: int,
    action_dim: int,
    algo: DictConfig,
    in_key: str,
    mask: TensorDictModuleBase | None,
    generators: Sequence[torch.Generator],
    device: str = "cpu",
) -> list[TensorDictSequential]:
    """``algo.num_q_nets`` independently initialised ``Q(s, a)`` nets (twin critics), each behind
    the mask, with ``algo.hidden_sizes``, ``algo.activation`` and ``algo.layer_norm``.

    Passing a list to ``SACLoss``/``TD3Loss`` keeps each net's own initialisation (a single net
    would be copied and its copies re-sampled by TorchRL from the global generator).
    """
    nets = []
    for _ in range(algo.num_q_nets):
        mlp = SeedBatchedMLP(
            obs_dim + action_dim,
            1,
            algo.hidden_sizes,
            activation_class(algo.activation),
            generators,
            device,
            algo.get("layer_norm", False),
        )
        q = TensorDictModule(mlp, in_keys=[in_key, "action"], out_keys=["state_action_value"])
        nets.append(prepend(mask, q))
    return nets
