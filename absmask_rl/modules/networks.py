"""Actor and critic factories: TorchRL MLPs with the input mask prepended (§4, Appendix C).

Each factory returns plain TorchRL/tensordict types (``ProbabilisticActor``,
``TensorDictSequential``) so TorchRL's losses consume them directly. When a mask view is given it is
the first module of the sequence and the MLP reads its output key; the action input of a critic is
never masked.
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh}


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
    device: str = "cpu",
) -> ProbabilisticActor:
    """SAC's tanh-Gaussian policy: ``MLP -> (loc, scale)`` on ``in_key``."""
    action_dim = action_spec.shape[-1]
    net = MLP(
        in_features=obs_dim,
        out_features=2 * action_dim,
        num_cells=list(hidden_sizes),
        activation_class=activation_class(activation),
        device=device,
    )
    params = TensorDictModule(
        nn.Sequential(net, NormalParamExtractor()), in_keys=[in_key], out_keys=["loc", "scale"]
    )
    return ProbabilisticActor(
        prepend(mask, params),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": action_spec.space.low.to(device),
            "high": action_spec.space.high.to(device),
        },
        return_log_prob=False,
        default_interaction_type="random",
    )


def make_q_networks(
    obs_dim: int,
    action_dim: int,
    algo: DictConfig,
    in_key: str,
    mask: TensorDictModuleBase | None,
    device: str = "cpu",
) -> list[TensorDictSequential]:
    """``algo.num_q_nets`` independently initialised ``Q(s, a)`` nets (twin critics), each behind
    the mask, with ``algo.hidden_sizes`` and ``algo.activation``.

    Passing a list to ``SACLoss``/``TD3Loss`` keeps PyTorch's default initialisation of each net
    (a single net would be copied and its copies re-sampled uniformly by TorchRL).
    """
    nets = []
    for _ in range(algo.num_q_nets):
        mlp = MLP(
            in_features=obs_dim + action_dim,
            out_features=1,
            num_cells=list(algo.hidden_sizes),
            activation_class=activation_class(algo.activation),
            device=device,
        )
        q = TensorDictModule(mlp, in_keys=[in_key, "action"], out_keys=["state_action_value"])
        nets.append(prepend(mask, q))
    return nets
