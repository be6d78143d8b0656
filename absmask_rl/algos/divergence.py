"""A seed of a batch that diverges stops alone: its agent is frozen, the other seeds train on.

Why masked updates: a non-finite loss or gradient in seed ``k`` must not end the batch (K - 1
healthy runs lost, and the divergence rate, itself a result, unmeasurable), and finding out which
seed went bad needs a host sync, which the hot loop must not make per update. So every update
computes, on the device, ``ok = alive & finite(seed's losses) & finite(seed's gradient norm)``,
zeroes the gradients of every seed that is not ``ok`` (the other seeds' slices are untouched: no
parameter is shared between seeds, see :mod:`absmask_rl.algos.sac`) and folds ``ok`` into
``alive``; for a lone seed it skips the optimizers' steps instead (fused Adam's ``found_inf``).
The training monitor reads ``alive`` at its one sync per collected batch
(:meth:`SeedHealth.newly_diverged`) and freezes a newly diverged seed: a copy of its slice of
every parameter, target network and optimizer moment, written back after every later update
(:meth:`SeedHealth.hold`), so its state stops changing (Adam's step count is shared by the seeds
and keeps counting). Between the update that diverged and that sync (``frames_per_batch *
utd_ratio`` updates, one by default) the seed's gradients are zero, so its parameters stay finite
and Adam coasts on its moments; the frozen state is the one at the sync. (A lone seed that
diverges ends its run at that sync; its last checkpoint is the last evaluation's.)

A diverged seed still acts and is evaluated in lockstep with the others (with its frozen, finite
policy), so its records run to the end of the job. Hand-written: neither TorchRL nor PyTorch
skips an optimizer step per slice of a parameter (``GradScaler``'s ``found_inf`` skips all of it).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor
from torch.optim import Optimizer


def per_seed_grad_norms(params: Sequence[Tensor], seed_dims: Sequence[int], n_seeds: int) -> Tensor:
    """``[K]``: each seed's gradient norm over its slices of ``params`` (no gradient: 0)."""
    grads = [(p.grad, d) for p, d in zip(params, seed_dims, strict=True) if p.grad is not None]
    if not grads:
        return torch.zeros(n_seeds, device=params[0].device if params else "cpu")
    if n_seeds == 1:  # one fused kernel for the whole list
        return torch.linalg.vector_norm(torch.stack(torch._foreach_norm([g for g, _ in grads]))).view(1)
    squares = [
        torch.linalg.vector_norm(g, dim=[i for i in range(g.ndim) if i != d]).square() for g, d in grads
    ]
    return torch.stack(squares).sum(0).sqrt()


class SeedHealth:
    """Which seeds of a batch still train. ``alive`` (``[K]`` bool, on the agent's device) is
    updated inside every update; :attr:`diverged` (seed index -> ``{"frame", "losses"}``) on the
    host, when the monitor finds a seed newly diverged."""

    def __init__(self, n_seeds: int, device: torch.device | str) -> None:
        self.alive = torch.ones(n_seeds, dtype=torch.bool, device=device)
        self.diverged: dict[int, dict] = {}
        self._targets: list[Tensor] = []
        self._frozen: list[Tensor] = []

    @property
    def n_seeds(self) -> int:
        return self.alive.shape[0]

    def guard(
        self, losses: Tensor, norms: Sequence[Tensor], optimizers: Sequence[tuple[Optimizer, Sequence[int]]]
    ) -> None:
        """After the backward, before the steps: ``losses`` ``[K]`` (every loss term of each
        seed, summed), ``norms`` ``[K]`` gradient norms (one per optimizer), ``optimizers`` the
        optimizers about to step, each with its parameters' seed dimensions. A seed that is not
        ``ok`` is not stepped: its gradients are zeroed; a lone seed's step is skipped whole, on
        the device, through the fused Adam's ``found_inf`` (as ``GradScaler`` skips a step)."""
        ok = self.alive & torch.isfinite(losses)
        for n in norms:
            ok = ok & torch.isfinite(n)
        self.alive.copy_(ok)
        bad = ~ok
        if self.n_seeds == 1:
            found_inf = bad.to(torch.float32).reshape(())
            for opt, _ in optimizers:
                opt.found_inf = found_inf
            return
        views: dict[tuple[int, int], Tensor] = {}
        for opt, dims in optimizers:
            params = [p for g in opt.param_groups for p in g["params"]]
            for p, d in zip(params, dims, strict=True):
                if p.grad is not None:
                    key = (p.grad.ndim, d)
                    if key not in views:
                        views[key] = bad.view([-1 if i == d else 1 for i in range(p.grad.ndim)])
                    p.grad.masked_fill_(views[key], 0.0)

    def hold(self) -> None:
        """After every step of an update: the frozen seeds' state back as it was frozen."""
        if self._targets:
            torch._foreach_copy_(self._targets, self._frozen)

    def newly_diverged(self) -> list[int]:
        """The seeds ``alive`` lost since the last call (one host sync)."""
        alive = self.alive.tolist()
        return [k for k, a in enumerate(alive) if not a and k not in self.diverged]

    def freeze(self, k: int, views: Sequence[Tensor], info: dict) -> None:
        """Seed ``k`` diverged (``info``: where and how); ``views``: its slices of every state
        tensor that changes, kept as they are now from here on."""
        self.diverged[k] = info
        self.alive[k] = False
        for v in views:
            self._targets.append(v)
            self._frozen.append(v.detach().clone())

    def all_diverged(self) -> bool:
        return len(self.diverged) == self.n_seeds

    def seed_state(self, k: int) -> dict | None:
        """What seed ``k``'s checkpoint keeps: its divergence, ``None`` while it trains."""
        return self.diverged.get(k)


def state_views(tensors: Sequence[tuple[Tensor, int | None]], k: int) -> list[Tensor]:
    """Seed ``k``'s slices (views) of the seed-batched tensors of ``tensors`` (``(tensor, seed
    dim)``; ``None``: shared by the seeds, left out)."""
    return [t.detach().narrow(d, k, 1) for t, d in tensors if d is not None and t.ndim > 0]
