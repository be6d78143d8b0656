"""``compile=true``: ``torch.compile`` of the seed-batched networks alone, not of the losses.

Why the networks and not the update: TorchRL's losses are the design card's, and compiling them
whole was slower on a CPU core (10-25 %, docs "Benchmarks"); the networks are where the
arithmetic is. What is compiled is :func:`~absmask_rl.modules.seed_batched.run_layers`, a pure
function of an MLP's input and parameters: the parameters TorchRL's losses lend their networks
(functional, target, detached, bf16 copies, ``[num_q, K, ...]`` stacks) are graph inputs, so
swapping them costs no recompile; a new input shape, grad mode or autocast state does (acting,
updating and evaluating each have theirs), with ``dynamic=False`` so that every graph is
specialised to its shapes. One compiled function serves every MLP of a process; its recompile
limit is raised to :data:`RECOMPILE_LIMIT` so that all of their graphs are kept (past it,
``torch.compile`` would silently run the rest eagerly).

``compile_mode`` is ``torch.compile``'s ``mode``; ``reduce-overhead`` (CUDA graphs) needs
``device=cuda`` and is not measured yet (no GPU run exists).
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from absmask_rl.modules.options import COMPILE_MODES as MODES
from absmask_rl.modules.seed_batched import SeedBatchedMLP, run_layers

RECOMPILE_LIMIT = 64


def compile_networks(roots: Iterable[nn.Module], mode: str = "default") -> int:
    """Every :class:`SeedBatchedMLP` under the modules of ``roots`` (other values are skipped)
    runs its layers through one compiled :func:`run_layers`; returns how many MLPs were switched."""
    if mode not in MODES:
        raise ValueError(f"compile_mode must be one of {MODES}, got {mode!r}")
    config = torch._dynamo.config
    config.recompile_limit = max(config.recompile_limit, RECOMPILE_LIMIT)
    compiled = torch.compile(run_layers, dynamic=False, mode=None if mode == "default" else mode)
    # TorchRL's losses keep their networks in the instance __dict__, outside the module registry.
    modules = [root for root in roots if isinstance(root, nn.Module)]
    tops = [top for root in modules for top in (root, *vars(root).values()) if isinstance(top, nn.Module)]
    mlps = {id(m): m for top in tops for m in top.modules() if isinstance(m, SeedBatchedMLP)}
    for mlp in mlps.values():
        mlp.layers_fn = compiled
    return len(mlps)


def compile_counts() -> dict[str, int]:
    """This process's ``torch.compile`` work so far, from ``torch._dynamo``'s own counters: graphs
    compiled, recompiles (compiles of :func:`run_layers` after its first: a new shape, grad mode
    or autocast state) and graph breaks (0 expected: the function is one graph)."""
    counters = torch._dynamo.utils.counters
    graphs = int(counters["stats"]["unique_graphs"])
    return {
        "graphs": graphs,
        "recompiles": max(0, int(counters["frames"]["ok"]) - 1),
        "graph_breaks": int(sum(counters["graph_break"].values())),
    }
