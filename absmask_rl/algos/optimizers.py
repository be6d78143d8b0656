"""Adam for one network plus the masks its loss steps (a separate param group for the mask lr)."""

from __future__ import annotations

from tensordict import TensorDictBase
from torch import Tensor
from torch.optim import Adam


def adam_with_masks(
    params: list[Tensor], lr: float, mask_params: list[Tensor], mask_lr: float | None
) -> Adam:
    """``mask_lr=None``: the masks share the network's lr (the paper's setting)."""
    groups = [{"params": params, "lr": lr}]
    if mask_params:
        groups.append({"params": mask_params, "lr": lr if mask_lr is None else mask_lr})
    return Adam(groups)


def trainable(params: TensorDictBase) -> list[Tensor]:
    """The leaves of a loss module's parameter tensordict that take gradients (not its buffers)."""
    return [p for p in params.values(True, True) if p.requires_grad]
