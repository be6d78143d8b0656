"""Seed-batched networks: K independent copies of one MLP, each layer one batched matrix product.

Why: a seed batch (``batch_seeds=K``) trains K independent agents in one process. One agent's
matrix products (batch 256 x 256 units) leave most of a CPU core or a GPU idle behind per-op
overhead; the same products for K agents in one ``baddbmm`` cost little more than one. Each seed
keeps its own weights, drawn from its own generator with PyTorch's default ``nn.Linear``
initialisation (``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and biases); no weight or
gradient is shared, and Adam, being elementwise, keeps the seeds independent.

Every parameter leads with the seed dimension (weights ``[K, in, out]``), and inputs are
``[K, ..., in]`` or, seed-major, ``[K * M, in]``. TorchRL's losses stack the Q nets in front of it
(``[num_q, K, in, out]``); lent those stacked parameters (:mod:`absmask_rl.algos.agent`), an
MLP runs all ``num_q * K`` networks at once on the same input and returns ``[num_q, K, ..., out]``.
Outputs come back in the input's dtype, so under ``torch.autocast`` only the matrix products and
activations run in low precision while losses and distributions stay in float32.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn


def linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """``x @ W + b`` per network: ``x`` is ``[E * K, N, in]`` (ensemble-major) for parameters
    ``[E, K, ...]`` lent with an ensemble dimension ``E`` in front, else ``[K, N, in]``."""
    if weight.ndim == 4:
        weight, bias = weight.flatten(0, 1), bias.flatten(0, 1)
    return torch.baddbmm(bias, x, weight)


def layer_norm(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Layer norm over the last dimension with one affine pair per network (shapes as :func:`linear`)."""
    if weight.ndim == 4:
        weight, bias = weight.flatten(0, 1), bias.flatten(0, 1)
    return torch.addcmul(bias, torch.nn.functional.layer_norm(x, x.shape[-1:]), weight)


def run_layers(
    h: Tensor,
    weights: list[Tensor],
    biases: list[Tensor],
    norm_weights: list[Tensor],
    norm_biases: list[Tensor],
    activation: Callable[[Tensor], Tensor],
) -> Tensor:
    """An MLP's layers on ``h`` (``[networks, N, in]``), from its parameters alone: the function
    ``compile=true`` hands to ``torch.compile`` (tensors in, tensors out, nothing to guard on but
    shapes, dtypes and the activation)."""
    last = len(weights) - 1
    for i in range(last + 1):
        h = linear(h, weights[i], biases[i])
        if i < last:
            if norm_weights:
                h = layer_norm(h, norm_weights[i], norm_biases[i])
            h = activation(h)
    return h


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
        return linear(x, self.weight, self.bias)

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
        return layer_norm(x, self.weight, self.bias)


ACTIVATION_FUNCTIONS: dict[type[nn.Module], Callable[[Tensor], Tensor]] = {
    nn.ReLU: torch.relu,
    nn.Tanh: torch.tanh,
    nn.LeakyReLU: torch.nn.functional.leaky_relu,  # nn.LeakyReLU's default slope, 0.01
}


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
        # A plain function, not the module: torch.compile guards on it, and one function is shared
        # by every MLP of the agent where each module instance would be a guard of its own.
        self.activation_fn = ACTIVATION_FUNCTIONS.get(activation_class, self.activation)
        self.in_features, self.out_features = in_features, out_features
        self.n_seeds = len(generators)
        self.layers_fn: Callable[..., Tensor] = run_layers  # compile_networks swaps in a compiled one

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
        h = self.layers_fn(
            h,
            [layer.weight for layer in self.layers],
            [layer.bias for layer in self.layers],
            [norm.weight for norm in self.norms],
            [norm.bias for norm in self.norms],
            self.activation_fn,
        )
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
