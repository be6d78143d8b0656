"""Adam for one network plus the masks its loss steps, and gradient clipping per seed."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torch.nn.utils import clip_grad_norm_
from torch.optim import Adam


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
