"""The critic head's backward (:class:`~absmask_rl.modules.networks.ScalarHeadLinear`) against
autograd's ``baddbmm`` backward: the layer alone, then whole updates with the path on and off,
interleaved in one process.

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_head.py [--repeats 9]

The layer: ``[networks, 256, 256] @ [networks, 256, 1]`` forward and backward, for 2 networks
(one seed's twin Q nets) and 16 (8 seeds'). The updates: SAC and TD3, ``mask=critic``,
cheetah-run, 20 + 20 distractors, fp32, ``batch_seeds`` 1 and 8; "off" routes the head through
plain ``baddbmm`` (the code before issue 51). Medians over interleaved repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time
import timeit

import torch
from common import agent_and_batches, cpu_model

from absmask_rl.modules import networks

PLAIN = networks._plain_cpu_float  # the path's own test: float32 CPU tensors outside autocast


def layer_us(networks_: int, fast: bool) -> float:
    x = torch.randn(networks_, 256, 256, requires_grad=True)
    w = torch.randn(networks_, 256, 1, requires_grad=True)
    b = torch.randn(networks_, 1, 1, requires_grad=True)
    upstream = torch.randn(networks_, 256, 1)
    head = networks.ScalarHeadLinear.apply if fast else torch.baddbmm

    def step() -> None:
        head(b, x, w).backward(upstream)

    step()
    return min(timeit.repeat(step, number=50, repeat=5)) / 50 * 1e6


def update_ms(agent, batches, fast: bool) -> float:
    networks._plain_cpu_float = PLAIN if fast else (lambda x, weight: False)  # "off": plain baddbmm
    start = time.perf_counter()
    for batch in batches:
        agent.update(batch)
    return (time.perf_counter() - start) / len(batches) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--updates", type=int, default=10)
    args = parser.parse_args()
    print(
        f"CPU: {cpu_model()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}, "
        f"{torch.get_num_threads()} thread(s)"
    )
    print("| head layer, forward + backward | autograd's baddbmm us | ScalarHeadLinear us | ratio |")
    print("| --- | --- | --- | --- |")
    for n in (2, 16):
        slow, fast = layer_us(n, False), layer_us(n, True)
        print(f"| {n} networks | {slow:.1f} | {fast:.1f} | {fast / slow:.3f} |", flush=True)
    print("| update | off ms | on ms | on / off (median of ratios) |")
    print("| --- | --- | --- | --- |")
    for algo in ("sac", "td3"):
        for k in (1, 8):
            agent, sample = agent_and_batches(algo, "critic", "cheetah-run", n_seeds=k)
            batches = [sample() for _ in range(args.updates)]
            update_ms(agent, batches[:2], True), update_ms(agent, batches[:2], False)
            off, on = [], []
            for _ in range(args.repeats):
                off.append(update_ms(agent, batches, False))
                on.append(update_ms(agent, batches, True))
            ratio = statistics.median(b / a for a, b in zip(off, on, strict=True))
            off_ms, on_ms = statistics.median(off), statistics.median(on)
            print(f"| {algo} K={k} | {off_ms:.2f} | {on_ms:.2f} | {ratio:.3f} |", flush=True)
    networks._plain_cpu_float = PLAIN


if __name__ == "__main__":
    main()
