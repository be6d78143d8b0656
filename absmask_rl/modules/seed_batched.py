"""Seed-batched networks: K independent copies of one MLP, each layer one batched matrix product.

Why: a seed batch (``batch_seeds=K``) trains K independent agents in one process. One agent's
matrix products (batch 256 x 256 units) leave most of a CPU core or a GPU idle behind per-op
overhead; the same products for K agents in one ``baddbmm`` cost little more than one. Each seed
keeps its own weights, drawn from its own generator with PyTorch's default ``nn.Linear``
initialisation (``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and biases); no weight or
gradient is shared, and Adam, being elementwise, keeps the seeds independent.

Every parameter leads with the seed dimension (weights ``[K, in, out]``), and inputs are
``[K, ..., in]`` or, seed-major, ``[K * M, in]``. TorchRL's losses stack the Q nets in front of it
(``[num_q, K, in, out]``); lent those stacked parameters (:mod:`absmask_rl.algos.q_ensemble`), an
MLP runs all ``num_q * K`` networks at once on the same input and returns ``[num_q, K, ..., out]``.
Outputs come back in the input's dtype, so under ``torch.autocast`` only the matrix products and
activations run in low precision while losses and distributions stay in float32.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn


class SeedBatchedLinear(nn.Module):
    """``y[k] = x[k] @ W[k] + b[k]`` for every seed ``k``; ``x`` is ``[K, N, in]``."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        bound = 1.0 / math.sqrt(in_features)
        weights, biases = [], []
        for g in generators:  # weight then bias from each seed's own generator
            weights.append((torch.rand(out_features, in_features, generator=g) * 2 - 1) * bound)
            biases.append((torch.rand(out_features, generator=g) * 2 - 1) * bound)
        # Stored as [K, in, out]: a layer is baddbmm(b, x, W) without a transpose.
        self.weight = nn.Parameter(torch.stack(weights).transpose(1, 2).contiguous().to(device))
        self.bias = nn.Parameter(torch.stack(biases).unsqueeze(1).to(device))

    @property
    def n_seeds(self) -> int:
        return self.weight.shape[0]

    def forward(self, x: Tensor) -> Tensor:
        """``x`` is ``[E * K, N, in]`` (ensemble-major) for parameters ``[E, K, ...]`` lent with an
        ensemble dimension ``E`` in front."""
        w, b = self.weight, self.bias
        if w.ndim == 4:
            w, b = w.flatten(0, 1), b.flatten(0, 1)
        return torch.baddbmm(b, x, w)

    def extra_repr(self) -> str:
        return f"n_seeds={self.n_seeds}, in_features={self.in_features}, out_features={self.out_features}"


class SeedBatchedLayerNorm(nn.Module):
    """``nn.LayerNorm`` over the last dimension with one affine pair per seed (``[K, 1, features]``,
    initialised as ``nn.LayerNorm``'s: weight 1, bias 0); ``x`` is ``[K, N, features]``."""

    def __init__(self, features: int, n_seeds: int, device: torch.device | str | None = None) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n_seeds, 1, features, device=device))
        self.bias = nn.Parameter(torch.zeros(n_seeds, 1, features, device=device))

    def forward(self, x: Tensor) -> Tensor:
        w, b = self.weight, self.bias
        if w.ndim == 4:  # lent with an ensemble dimension, as SeedBatchedLinear
            w, b = w.flatten(0, 1), b.flatten(0, 1)
        return torch.addcmul(b, torch.nn.functional.layer_norm(x, x.shape[-1:]), w)


class SeedBatchedMLP(nn.Module):
    """K independent MLPs ``in -> hidden... -> out``; several inputs are concatenated (as TorchRL's
    ``MLP`` does for ``Q(s, a)``). ``layer_norm``: a :class:`SeedBatchedLayerNorm` after every
    hidden linear layer, before its activation (the LayerNorm MLP of recent state-based agents)."""

    def __init__(
        self,
        in_features: int,
        out_features: int,
        hidden_sizes: Sequence[int],
        activation_class: type[nn.Module],
        generators: Sequence[torch.Generator],
        device: torch.device | str | None = None,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        sizes = [in_features, *hidden_sizes, out_features]
        self.layers = nn.ModuleList(
            SeedBatchedLinear(i, o, generators, device) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.norms = nn.ModuleList(
            SeedBatchedLayerNorm(h, len(generators), device) for h in (hidden_sizes if layer_norm else ())
        )
        self.activation = activation_class()
        self.in_features, self.out_features = in_features, out_features
        self.n_seeds = len(generators)

    def forward(self, *inputs: Tensor) -> Tensor:
        """``[K, ..., out]`` (or seed-major ``[K * M, out]``); ``[E, K, ..., out]`` for parameters
        lent with an ensemble dimension ``E`` in front, every member on the same input."""
        x = inputs[0] if len(inputs) == 1 else torch.cat(inputs, -1)
        lead = x.shape[:-1]
        h = x.reshape(self.n_seeds, -1, self.in_features)
        ensemble = self.layers[0].weight.shape[:-3]
        if ensemble:
            h = h.expand(*ensemble, *h.shape).flatten(0, 1)
            lead = (*ensemble, *lead)
        last = len(self.layers) - 1
        norms = self.norms
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < last:
                h = self.activation(norms[i](h) if norms else h)
        return h.reshape(*lead, self.out_features).to(x.dtype)


def orthogonal_(mlp: SeedBatchedMLP, last_gain: float, generators: Sequence[torch.Generator]) -> nn.Module:
    """PPO's initialisation (Appendix C.2, the released code's ``layer_init``), seed by seed:
    orthogonal weights of gain ``sqrt(2)`` (``last_gain`` for the output layer) drawn from each
    seed's own generator, layer after layer, and zero biases. Returns ``mlp``, re-initialised."""
    last = len(mlp.layers) - 1
    with torch.no_grad():
        for i, layer in enumerate(mlp.layers):
            gain = last_gain if i == last else math.sqrt(2)
            for k, g in enumerate(generators):
                w = torch.empty(layer.out_features, layer.in_features)
                nn.init.orthogonal_(w, gain=gain, generator=g)
                layer.weight[k].copy_(w.T)
            layer.bias.zero_()
    return mlp


class SeedBatchedLogStd(nn.Module):
    """``loc -> (loc, scale)`` with a state-independent ``scale = exp(log_std)`` per seed and action
    dimension (``log_std`` is ``[K, action_dim]``), floored at 1e-4 as TorchRL's
    ``AddStateIndependentNormalScale``, which keeps one scale for the whole batch. ``loc`` is
    ``[K, ..., action_dim]`` or seed-major ``[K * M, action_dim]``."""

    def __init__(self, n_seeds: int, action_dim: int, init: float, device: torch.device | str | None = None):
        super().__init__()
        self.log_std = nn.Parameter(torch.full((n_seeds, action_dim), float(init), device=device))

    def forward(self, loc: Tensor) -> tuple[Tensor, Tensor]:
        k, a = self.log_std.shape
        scale = self.log_std.exp().clamp_min(1e-4).unsqueeze(1)
        return loc, scale.expand(k, loc.numel() // (k * a), a).reshape(loc.shape)
