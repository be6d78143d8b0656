"""Adam for one network plus the masks its loss steps."""

from __future__ import annotations

from tensordict import TensorDictBase
from torch import Tensor
from torch.optim import Adam


def adam_with_masks(
    params: list[Tensor], lr: float, mask_params: list[Tensor], mask_lr: float | None
) -> Adam:
    """``mask_lr=None`` (the paper's setting): the masks join the network's param group; otherwise
    they get a group of their own. ``foreach``: one fused update per group instead of a Python loop
    over tensors (measured: an extra single-tensor group costs more than the mask's forward)."""
    if mask_lr is None or mask_lr == lr:
        return Adam([{"params": params + mask_params, "lr": lr}], foreach=True)
    return Adam([{"params": params, "lr": lr}, {"params": mask_params, "lr": mask_lr}], foreach=True)


def trainable(params: TensorDictBase) -> list[Tensor]:
    """The leaves of a loss module's parameter tensordict that take gradients (not its buffers)."""
    return [p for p in params.values(True, True) if p.requires_grad]
