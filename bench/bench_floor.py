"""The seed-batched update against this machine's matrix-product floor, for SAC and TD3.

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_floor.py [--algos sac td3] [--ks 1 8 16]
                                      [--precisions fp32 bf16] [--updates 30] [--task cheetah-run]
                                      [--compile false true] [--floor-repeats 50] [--masks critic stg]

For each (algorithm, mask preset, ``batch_seeds`` K, precision), one thread, 20 + 20
distractors, the real TorchRL loss on a real replay batch:

- **GFLOP per update**: counted by ``torch.utils.flop_counter.FlopCounterMode`` (it counts the
  matrix products, which are all but a few percent of an MLP update's arithmetic);
- **update ms** (median over pairs of updates, one TD3 actor cycle, of ``--updates`` after
  warm-up) and the **achieved GFLOP/s**;
- **floor ms**: every matrix product the update runs (recorded at the dispatcher, forward and
  backward: the op, its operand shapes and dtype), each timed alone on fresh contiguous operands
  in this process, summed; **% of floor** = floor ms / update ms, and the floor's GFLOP/s (what the
  same products reach back to back);
- **split** of the update's time (``torch.profiler``, self CPU time of the aten ops): matrix
  products, elementwise, casts and copies, other aten ops, and the rest (Python, TorchRL and
  tensordict bookkeeping, optimizer loops) = update time minus the ops' time.

With ``--compile false true`` each row is followed by the same agent with ``compile=true``: its
update ms after the compiling warm-up, against the eager row's floor (the same products); its
split is not profiled (inductor's kernels are not aten ops).

Why a floor of the update's own shapes and not a peak ``bmm``: an MLP of 256 units on a batch of
256 is many small products, and what they can reach is the ceiling a rewrite of the update could
approach. Pin the process; compare rows of one run (this machine drifts 10-20 % between minutes).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter

import torch
from common import agent_and_batches, cpu_model
from torch.profiler import ProfilerActivity, profile
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

aten = torch.ops.aten
CYCLE = 2  # updates per measurement: one TD3 actor cycle (policy_delay=2); SAC updates alike
MATMULS = {aten.mm.default, aten.bmm.default, aten.addmm.default, aten.baddbmm.default}
MATMUL_NAMES = ("aten::mm", "aten::bmm", "aten::addmm", "aten::baddbmm", "aten::matmul", "aten::linear")
SPLIT = ("matmul", "elementwise", "casts", "other aten", "rest")
CAST_NAMES = ("aten::to", "aten::_to_copy", "aten::copy_", "aten::clone", "aten::contiguous")


class MatmulRecorder(TorchDispatchMode):
    """The matrix products run under it: ``(op, operand shapes, dtype)`` and how often."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: Counter = Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in MATMULS:
            shapes = tuple(tuple(a.shape) if isinstance(a, torch.Tensor) else a for a in args)
            dtype = next(a.dtype for a in args if isinstance(a, torch.Tensor))
            self.calls[(func, shapes, dtype)] += 1
        return func(*args, **(kwargs or {}))


def time_alone(func, shapes: tuple, dtype: torch.dtype, repeats: int = 50) -> float:
    """Seconds per call of one recorded product on fresh contiguous operands (median of 5 rounds
    of ``repeats`` calls, after ``min(repeats, 5)`` warm-up calls)."""
    args = [torch.randn(s, dtype=dtype) if isinstance(s, tuple) else s for s in shapes]
    for _ in range(min(repeats, 5)):
        func(*args)
    rounds = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            func(*args)
        rounds.append((time.perf_counter() - start) / repeats)
    return statistics.median(rounds)


def split(agent, sample, updates: int) -> dict[str, float]:
    """Mean ms per update in each category (self CPU time of the aten ops; ``rest``: the
    remainder of the wall time)."""
    batches = [sample() for _ in range(updates)]
    start = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for b in batches:
            agent.update(b)
    wall = (time.perf_counter() - start) * 1e3 / updates
    out = dict.fromkeys(("matmul", "elementwise", "casts", "other aten"), 0.0)
    reductions = ("sum", "mean", "norm", "max", "min", "amax", "var", "std")
    for e in prof.key_averages():
        if not e.key.startswith("aten::"):
            continue
        ms = e.self_cpu_time_total / 1e3 / updates
        if e.key in MATMUL_NAMES:
            out["matmul"] += ms
        elif e.key in CAST_NAMES:
            out["casts"] += ms
        elif e.key.removeprefix("aten::").rstrip("_") in reductions or "foreach" in e.key or "empty" in e.key:
            out["other aten"] += ms
        else:
            out["elementwise"] += ms
    out["rest"] = max(0.0, wall - sum(out.values()))
    out["profiled wall"] = wall
    return out


def update_seconds(agent, sample, updates: int) -> float:
    """Median seconds per update over whole TD3 actor cycles."""
    times = []
    for _ in range(max(1, updates // CYCLE)):
        batches = [sample() for _ in range(CYCLE)]
        start = time.perf_counter()
        for b in batches:
            agent.update(b)
        times.append((time.perf_counter() - start) / CYCLE)
    return statistics.median(times)


def measure_compiled(
    algo: str, k: int, precision: str, task: str, updates: int, eager: dict, mask: str = "critic"
) -> dict:
    """``compile=true``'s update time against ``eager``'s floor (the same products)."""
    overrides = [f"precision={precision}", "compile=true"]
    agent, sample = agent_and_batches(algo, mask, task, n_seeds=k, overrides=overrides)
    for _ in range(6):  # the compiles happen here
        agent.update(sample())
    update_s = update_seconds(agent, sample, updates)
    return {
        **eager,
        "update_ms": update_s * 1e3,
        "gflops": eager["gflop"] / update_s,
        "pct_floor": 100 * eager["floor_ms"] / 1e3 / update_s,
        **{f"split {name}": float("nan") for name in SPLIT},
    }


def measure(
    algo: str, k: int, precision: str, task: str, updates: int, floor_repeats: int = 50, mask: str = "critic"
) -> dict[str, float]:
    agent, sample = agent_and_batches(algo, mask, task, n_seeds=k, overrides=[f"precision={precision}"])
    for _ in range(6):
        agent.update(sample())
    # TD3 updates its actor every policy_delay (2) updates: count, record and time whole cycles.
    with FlopCounterMode(display=False) as counter:
        for _ in range(CYCLE):
            agent.update(sample())
    flops = counter.get_total_flops() / CYCLE
    recorder = MatmulRecorder()
    with recorder:
        for _ in range(CYCLE):
            agent.update(sample())
    update_s = update_seconds(agent, sample, updates)
    calls = recorder.calls.items()
    floor_s = sum(n * time_alone(f, shapes, dtype, floor_repeats) for (f, shapes, dtype), n in calls) / CYCLE
    return {
        "gflop": flops / 1e9,
        "update_ms": update_s * 1e3,
        "gflops": flops / update_s / 1e9,
        "floor_ms": floor_s * 1e3,
        "floor_gflops": flops / floor_s / 1e9,
        "pct_floor": 100 * floor_s / update_s,
        "products": sum(recorder.calls.values()) / CYCLE,
        **{f"split {name}": v for name, v in split(agent, sample, max(5, updates // 3)).items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "td3"])
    parser.add_argument("--ks", nargs="+", type=int, default=[1, 8, 16])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    parser.add_argument("--updates", type=int, default=30)
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument(
        "--floor-repeats",
        type=int,
        default=50,
        help="calls per timing round of each product (1: emulated bf16)",
    )
    parser.add_argument("--compile", nargs="+", default=["false"], choices=["false", "true"])
    parser.add_argument("--masks", nargs="+", default=["critic"], help="mask presets (conf/mask/)")
    args = parser.parse_args()
    threads = torch.get_num_threads()
    print(f"torch {torch.__version__}, {threads} thread(s), task {args.task}, 20 + 20 distractors")
    print(f"CPU: {cpu_model()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    head = (
        "| algo | mask | K | precision | compile | GFLOP/update | update ms | GFLOP/s | floor ms "
        "| floor GFLOP/s | % of floor | products | matmul ms | elementwise ms | casts ms "
        "| other aten ms | rest ms |"
    )
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    for algo in args.algos:
        for mask in args.masks:
            for precision in args.precisions:
                for k in args.ks:
                    eager = measure(algo, k, precision, args.task, args.updates, args.floor_repeats, mask)
                    for compiled in args.compile:
                        r = eager
                        if compiled == "true":
                            r = measure_compiled(algo, k, precision, args.task, args.updates, eager, mask)
                        print_row(algo, mask, k, precision, compiled, r)


def print_row(algo: str, mask: str, k: int, precision: str, compiled: str, r: dict) -> None:
    cells = [
        algo,
        mask,
        k,
        precision,
        compiled,
        f"{r['gflop']:.2f}",
        f"{r['update_ms']:.1f}",
        f"{r['gflops']:.0f}",
        f"{r['floor_ms']:.1f}",
        f"{r['floor_gflops']:.0f}",
        f"{r['pct_floor']:.0f} %",
        r["products"],
        *(f"{r[f'split {n}']:.1f}" for n in SPLIT),
    ]
    print("| " + " | ".join(map(str, cells)) + " |", flush=True)


if __name__ == "__main__":
    main()
