"""Mixed precision for the networks of an update (``precision`` config key).

``bf16`` runs the updates' forward passes under ``torch.autocast`` with bfloat16: matrix products
and activations in bf16 (CPUs with AMX and recent GPUs run them several times faster), float32
master weights, optimizer states, losses and distributions (the seed-batched MLPs return float32).
``fp32`` (the default) changes nothing. Acting and evaluation always run in float32.

Why :meth:`Precision.autocast` takes the loss and the parameter sets a block reads: autocast
caches a cast only for a leaf that requires grad, so the functional, target and detached weights
TorchRL's losses lend their networks were re-cast in every forward, and under TorchRL's ``vmap``
of the Q ensemble (replaced since by one batched call, :mod:`absmask_rl.algos.q_ensemble`)
autocast saw ``baddbmm`` split into a bf16 product and a float32 bias add, so activations were
cast again at every layer. So the block casts every seed-batched layer's weight and bias once,
differentiably (the gradient reaches the float32 master weight through the cast, as through
autocast's own), and lends the copies to the loss for its duration: every network then runs
autocast's plain ``baddbmm`` (products, bias adds, activations in bf16), and one SAC
``batch_seeds=8`` update took ~24 % less time on a CPU core (docs "Benchmarks"). One cast per
block, not per update: TD3 steps the critic between its two losses, so each block casts what it
reads.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torch import nn

from absmask_rl.modules.options import PRECISIONS
from absmask_rl.modules.seed_batched import SeedBatchedLinear


def fast_bf16(device: str) -> bool:
    """Whether ``device`` has fast bf16 matrix units: a CUDA GPU of compute capability 8.0 or later
    (Ampere: bf16 tensor cores) or a CPU with AMX tiles (where bf16 products measured 4.5x fp32's,
    docs "Benchmarks"). AVX512-BF16 alone is not counted; on an AVX2-only CPU bf16 products are
    emulated (a ``[8, 256, 256]`` product measured ~90x slower than fp32, a ``batch_seeds=8`` SAC
    update ~12x)."""
    if str(device).startswith("cuda"):
        return torch.cuda.get_device_capability(torch.device(device)) >= (8, 0)
    amx = getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)  # torch's own CPU probe
    return bool(amx())


def resolve_precision(name: str, device: str) -> str:
    """``auto``: ``bf16`` where the device has fast bf16 matrix units (:func:`fast_bf16`), else
    ``fp32``; other names as they are. Resolved before a run starts, so its ``config.yaml`` says
    which precision it trained in."""
    if name != "auto":
        return name
    return "bf16" if fast_bf16(device) else "fp32"


def bf16_slowdown(size: int = 128, repeats: int = 3) -> float:
    """How many times slower a bf16 ``[1, size, size]`` product runs than fp32's on this CPU, one
    thread, now (the best of ``repeats``; ~0.1 s where bf16 is emulated)."""

    def best(dtype: torch.dtype) -> float:
        a = torch.randn(1, size, size).to(dtype)
        torch.bmm(a, a)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            torch.bmm(a, a)
            times.append(time.perf_counter() - start)
        return min(times)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return best(torch.bfloat16) / best(torch.float32)
    finally:
        torch.set_num_threads(threads)


def slow_bf16_warning(name: str, device: str) -> str | None:
    """The one warning a run prints at start when it was asked for ``precision=bf16`` on a device
    without fast bf16 matrix units (:func:`fast_bf16`), with the measured (CPU) or known (GPU)
    reason and the advice; ``None`` otherwise."""
    if name != "bf16" or fast_bf16(device):
        return None
    advice = "precision=auto picks fp32 here (bf16 is for CPUs with AMX, GPUs of compute capability >= 8.0)"
    if str(device).startswith("cuda"):
        major, minor = torch.cuda.get_device_capability(torch.device(device))
        return (
            f"precision=bf16 on {device} (compute capability {major}.{minor} < 8.0, no bf16 tensor "
            f"cores): bf16 products are not faster than fp32 there; {advice}"
        )
    capability = torch.backends.cpu.get_cpu_capability()
    return (
        f"precision=bf16 on a CPU without AMX (torch CPU capability {capability}): a bf16 matrix "
        f"product took {bf16_slowdown():.1f}x the time of fp32 just now (a batch_seeds=8 SAC update "
        f"measured ~12x slower on an AVX2 CPU); {advice}"
    )


@dataclass(frozen=True)
class Precision:
    name: str = "fp32"
    device_type: str = "cpu"

    def __post_init__(self) -> None:
        if self.name not in PRECISIONS[:2]:
            allowed = PRECISIONS[:2]  # "auto" is resolved to one of them first
            raise ValueError(f"precision must be one of {allowed}, got {self.name!r}")

    @contextlib.contextmanager
    def autocast(self, loss: nn.Module | None = None, params: tuple[str, ...] = ()) -> Iterator[None]:
        """Autocast for a block of ``loss``'s calls; ``params`` names the loss's parameter sets the
        block reads (``"qvalue_network_params"``, ``"target_actor_network_params"``, ...). A name
        left out is still correct, only cast in every forward again."""
        if self.name == "fp32":
            yield
            return
        with torch.autocast(self.device_type, dtype=torch.bfloat16), _lend_bf16(loss, params):
            yield


def _matmul_keys(network: nn.Module) -> set[tuple[str, ...]]:
    """The parameter keys of ``network``'s seed-batched layers (the operands of its products)."""
    return {
        (*name.split("."), leaf)
        for name, module in network.named_modules()
        if isinstance(module, SeedBatchedLinear)
        for leaf in ("weight", "bias")
    }


@contextlib.contextmanager
def _lend_bf16(loss: nn.Module | None, params: tuple[str, ...]) -> Iterator[None]:
    """``loss.<name>`` reads a bf16 copy of each named parameter set's layer weights and biases
    inside the block. The copy goes in the loss's instance ``__dict__``, which attribute lookup
    reads before ``nn.Module``'s registry; TorchRL's cached derived sets (the detached critic) are
    erased on the way in and out so that they derive from the copy inside and the master outside."""
    if loss is None or not params:
        yield
        return
    lent = {}
    for name in params:
        network = getattr(loss, name.removeprefix("target_").removesuffix("_params"))
        keys = _matmul_keys(network)
        master = getattr(loss, name)
        cast = {k: v.to(torch.bfloat16) if k in keys else v for k, v in master.items(True, True)}
        lent[name] = TensorDict(cast, batch_size=master.batch_size)
    loss._erase_cache()
    loss.__dict__.update(lent)
    try:
        yield
    finally:
        for name in lent:
            del loss.__dict__[name]
        loss._erase_cache()
