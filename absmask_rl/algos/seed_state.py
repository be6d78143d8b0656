"""One seed's slice of a seed-batched agent's state: what each seed's ``checkpoint.pt`` holds.

A batched agent's tensors carry the seed dimension: dim 0 for the actor, the masks, SAC's
``log_alpha``, PPO's critic and log-stds, and their optimizer states; dim 1 for the Q nets, which
TorchRL's losses stack in front (``[num_q, K, ...]``). Everything else (action bounds,
``alpha_init``, Adam's step count) is shared by the seeds and copied as is. A seed's slice keeps
its seed dimension with size 1, so it is exactly the state of the same agent run alone
(``batch_seeds=1``) and slices concatenate back along the same dimensions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor
from torch.optim import Optimizer

from absmask_rl.algos.divergence import state_views


class IncompatibleStateError(ValueError):
    """A seed state that this version of an agent cannot load (for example one written before its
    networks changed shape). The run lifecycle reports it as a bad checkpoint, naming the file."""


# Seed-batched leaves of a loss state dict: the weights of every SeedBatchedMLP
# (``...layers.<i>.weight`` / ``.bias``, its LayerNorms' ``...norms.<i>.*``), Q-net ones stacked
# behind TorchRL's num_q dimension, and SAC's per-seed log_alpha.
Q_PREFIXES = ("qvalue_network_params.", "target_qvalue_network_params.")


def take_seed(tensor: Tensor, dim: int | None, k: int) -> Tensor:
    """Seed ``k``'s slice along ``dim`` (kept, size 1), or a copy of a shared tensor (``dim=None``)."""
    return tensor.detach().clone() if dim is None else tensor.detach().narrow(dim, k, 1).clone()


def loss_seed_dim(key: str) -> int | None:
    """The seed dimension of a TorchRL loss state-dict entry, ``None`` if shared by the seeds."""
    if key == "log_alpha" or key.endswith(".log_std"):  # SAC's entropy coefficients, PPO's log-stds
        return 0
    parts = key.split(".")
    if len(parts) < 3 or parts[-3] not in ("layers", "norms") or parts[-1] not in ("weight", "bias"):
        return None
    return 1 if key.startswith(Q_PREFIXES) else 0


def loss_state(state: Mapping[str, Tensor], k: int) -> dict[str, Tensor]:
    return {key: take_seed(v, loss_seed_dim(key), k) for key, v in state.items()}


def optimizer_state(optimizer: Optimizer, seed_dims: Sequence[int], k: int) -> dict:
    """Seed ``k``'s slice of an optimizer's ``state_dict`` (``seed_dims`` in param-group order)."""
    state = optimizer.state_dict()
    sliced = {
        i: {
            name: take_seed(v, seed_dims[i] if isinstance(v, Tensor) and v.ndim > 0 else None, k)
            if isinstance(v, Tensor)
            else v
            for name, v in s.items()
        }
        for i, s in state["state"].items()
    }
    return {"state": sliced, "param_groups": state["param_groups"]}


def agent_state(agent, k: int | None = None) -> dict:
    """An off-policy agent's ``loss``, ``masks`` and ``optimizers`` states: the whole batch's
    (``k=None``) or seed ``k``'s, as the same agent run alone would hold them."""
    if k is None:
        return {
            "loss": agent.loss.state_dict(),
            "masks": agent.method.state_dict(),
            "optimizers": {name: opt.state_dict() for name, opt in agent.optimizers.items()},
        }
    return {
        "loss": loss_state(agent.loss.state_dict(), k),
        "masks": agent.method.seed_state_dict(k),
        "optimizers": {
            name: optimizer_state(opt, agent.seed_dims[name], k) for name, opt in agent.optimizers.items()
        },
        "diverged": agent.health.seed_state(k),
    }


def state_tensors(
    loss, method, optimizers: Mapping[str, Optimizer], seed_dims: Mapping[str, Sequence[int]]
) -> list[tuple[Tensor, int | None]]:
    """Every tensor of an agent's state that an update changes, with its seed dimension (``None``:
    shared by the seeds): the loss module's (networks, targets, SAC's entropy coefficient), the
    masks' and the optimizers' moments. The live tensors, not copies."""
    out = [(v, loss_seed_dim(key)) for key, v in loss.state_dict().items()]
    out += [(v, 0) for state in method.state_dict().values() for v in state.values()]
    for name, opt in optimizers.items():
        params = [p for g in opt.param_groups for p in g["params"]]
        for p, d in zip(params, seed_dims[name], strict=True):
            out += [(v, d) for v in opt.state.get(p, {}).values() if isinstance(v, Tensor) and v.ndim > 0]
    return out


def join_loss_states(states: Sequence[Mapping[str, Tensor]]) -> dict[str, Tensor]:
    """The batch's loss state from its seeds' slices (the inverse of :func:`loss_state`)."""
    out = {}
    for key, first in states[0].items():
        dim = loss_seed_dim(key)
        out[key] = first if dim is None else torch.cat([s[key] for s in states], dim)
    return out


def join_optimizer_states(states: Sequence[dict], seed_dims: Sequence[int]) -> dict:
    """An optimizer's ``state_dict`` from its seeds' slices (the inverse of :func:`optimizer_state`)."""
    joined = {}
    for i, first in states[0]["state"].items():
        joined[i] = {
            name: torch.cat([s["state"][i][name] for s in states], seed_dims[i])
            if isinstance(v, Tensor) and v.ndim > 0
            else v
            for name, v in first.items()
        }
    return {"state": joined, "param_groups": states[0]["param_groups"]}


def load_agent_state(agent, states: Sequence[dict]) -> None:
    """Load an off-policy agent from its seeds' states, seed ``k`` from ``states[k]``."""
    saved, expected = sorted(states[0]["optimizers"]), sorted(agent.optimizers)
    if saved != expected:  # e.g. mask=shared before its mask had an optimizer of its own
        raise IncompatibleStateError(
            f"this checkpoint holds the optimizers {saved}, this version's agent has {expected}; "
            "it was written by an older version and cannot be resumed (train the run again)"
        )
    agent.loss.load_state_dict(join_loss_states([s["loss"] for s in states]))
    load_mask_states(agent.method, states)
    for name, opt in agent.optimizers.items():
        opt.load_state_dict(
            join_optimizer_states([s["optimizers"][name] for s in states], agent.seed_dims[name])
        )
    refreeze(agent, states)


def freeze(agent, k: int, info: dict, optimizers=None, seed_dims=None) -> None:
    """Freeze diverged seed ``k`` of an agent (:class:`~absmask_rl.algos.divergence.SeedHealth`):
    its slice of every tensor of :func:`state_tensors` stays as it is now."""
    tensors = state_tensors(
        agent.loss, agent.method, optimizers or agent.optimizers, seed_dims or agent.seed_dims
    )
    agent.health.freeze(k, state_views(tensors, k), info)


def refreeze(agent, states: Sequence[dict]) -> None:
    """A resumed batch keeps its diverged seeds frozen."""
    for k, state in enumerate(states):
        if state["diverged"] is not None:
            agent.freeze(k, state["diverged"])


def load_mask_states(method, states: Sequence[dict]) -> None:
    """Load a batch's masks from its seeds' states (``states[k]["masks"]``, seed dimension 0)."""
    method.load_state_dict(
        {
            name: {key: torch.cat([s["masks"][name][key] for s in states]) for key in keys}
            for name, keys in states[0]["masks"].items()
        }
    )
