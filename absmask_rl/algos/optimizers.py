"""The optimizers of an actor-critic agent and its masks (one rule for SAC and TD3), and gradient
clipping per seed.

Which optimizer steps a mask: a mask trained by one loss joins that loss's network optimizer; a
mask trained by both (``mask=shared``) gets an optimizer of its own, ``"mask"``, which the agent
steps once per update, on the sum of the gradients the update's losses gave it. That is the
paper's Eq. 2, ``phi <- phi - eta_phi grad_phi L``, with ``L`` the sum of the losses that train
the mask: one step, one learning rate ``eta_phi`` (``mask.lr``; null: the critic's), one set of
Adam moments, whatever the algorithm's schedule of losses (TD3's delayed actor loss adds its
gradient on the updates that compute it)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torch.nn.utils import clip_grad_norm_
from torch.optim import Adam

from absmask_rl.methods.base import Method

MASK_OPTIMIZER = "mask"


def adam(params: list[Tensor] | list[dict], lr: float | None = None) -> Adam:
    """Adam with PyTorch's fused kernel (one kernel per step on CPU and CUDA; measured 7-8 % faster
    per SAC update than ``foreach`` here)."""
    return Adam(params, fused=True) if lr is None else Adam(params, lr=lr, fused=True)


def adam_with_masks(
    params: list[Tensor], lr: float, mask_params: list[Tensor], mask_lr: float | None
) -> Adam:
    """``mask_lr=None`` (the paper's setting): the masks join the network's param group; otherwise
    they get a group of their own (measured: an extra single-tensor group costs more than the
    mask's forward)."""
    if mask_lr is None or mask_lr == lr:
        return adam([{"params": params + mask_params, "lr": lr}])
    return adam([{"params": params, "lr": lr}, {"params": mask_params, "lr": mask_lr}])


def trainable(params: TensorDictBase) -> list[Tensor]:
    """The leaves of a loss module's parameter tensordict that take gradients (not its buffers)."""
    return [p for p in params.values(True, True) if p.requires_grad]


def clip_grad_norm_per_seed(params: Sequence[Tensor], seed_dims: Sequence[int], max_norm: float) -> Tensor:
    """``torch.nn.utils.clip_grad_norm_`` applied to each seed of a seed batch on its own.

    Seed ``k``'s norm is taken over its slices of every gradient (``seed_dims[i]`` is the seed
    dimension of ``params[i]``) and only its slices are scaled, so one seed's large gradient never
    shrinks another's. Same formula as PyTorch: scale by ``min(1, max_norm / (norm + 1e-6))``.
    Hand-written: PyTorch clips one global norm. Returns the per-seed norms before clipping.
    """
    grads = [(p.grad, d) for p, d in zip(params, seed_dims, strict=True) if p.grad is not None]
    if all(g.shape[d] == 1 for g, d in grads):  # one seed: PyTorch's own (fused) clipping
        return clip_grad_norm_([p for p in params if p.grad is not None], max_norm, foreach=True).reshape(1)
    norms = torch.stack(
        [torch.linalg.vector_norm(g, dim=[i for i in range(g.ndim) if i != d]) for g, d in grads]
    )
    total = torch.linalg.vector_norm(norms, dim=0)
    coef = torch.clamp(max_norm / (total + 1e-6), max=1.0)
    for g, d in grads:
        g.mul_(coef.view([-1 if i == d else 1 for i in range(g.ndim)]))
    return total


def actor_critic_optimizers(
    networks: dict[str, tuple[list[Tensor], int, float]], method: Method
) -> tuple[dict[str, Adam], dict[str, list[int]], dict[str, list[Tensor]]]:
    """``networks``: loss name (``"critic"``, ``"actor"``) -> (its network's trainable tensors,
    their seed dimension, learning rate). Returns the optimizers (one per network, plus
    ``"mask"`` for a mask both losses train), each optimizer's seed dimensions in its parameter
    order, and each loss's backward inputs (its network's tensors and every mask it trains)."""
    trained_masks = {name: method.trained_parameters(name) for name in networks}
    shared = [p for p in trained_masks["critic"] if any(p is q for q in trained_masks["actor"])]
    optimizers, seed_dims, trained = {}, {}, {}
    for name, (params, seed_dim, lr) in networks.items():
        own = [p for p in trained_masks[name] if all(p is not q for q in shared)]
        optimizers[name] = adam_with_masks(params, lr, own, method.lr)
        seed_dims[name] = [seed_dim] * len(params) + [0] * len(own)
        trained[name] = params + trained_masks[name]
    if shared:
        optimizers[MASK_OPTIMIZER] = adam(
            shared, method.lr if method.lr is not None else networks["critic"][2]
        )
        seed_dims[MASK_OPTIMIZER] = [0] * len(shared)
    return optimizers, seed_dims, trained
