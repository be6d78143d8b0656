"""The batched Q ensemble against TorchRL's own ``vmap`` of it, interleaved in one process.

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_q_ensemble.py [--algos sac td3] [--ks 1 8 16]
                                                                [--repeats 7] [--updates 10]

Two agents of the same config (``mask=critic``, 20 + 20, cheetah-run, fp32, one thread): one as
built (``algos/q_ensemble.py``: all ``num_q * K`` critics in one ``baddbmm`` per layer), one with
the parent loss's ``_make_vmap`` restored (TorchRL's ``vmap`` over the Q nets, what the agents
ran before). Each repeat times ``--updates`` updates of each on the same batches; the table gives
the median ms per update and the median of the per-repeat ratios (interleaving cancels most of
this machine's drift between minutes).
"""

from __future__ import annotations

import argparse

import torch
from common import agent_and_batches, cpu_model, interleaved
from common import update_rate as rate
from torchrl.objectives import SACLoss, TD3Loss

TORCHRL_LOSS = {"sac": SACLoss, "td3": TD3Loss}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "td3"])
    parser.add_argument("--ks", nargs="+", type=int, default=[1, 8, 16])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--updates", type=int, default=10)
    args = parser.parse_args()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), cheetah-run, mask=critic, 20 + 20"
    )
    print(f"CPU: {cpu_model()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    print("| algo | K | batched ms/update | vmap ms/update | speed-up |")
    print("| --- | --- | --- | --- | --- |")
    for algo in args.algos:
        for k in args.ks:
            batched, sample = agent_and_batches(algo, "critic", "cheetah-run", n_seeds=k)
            vmapped, _ = agent_and_batches(algo, "critic", "cheetah-run", n_seeds=k)
            TORCHRL_LOSS[algo]._make_vmap(vmapped.loss)
            batches = [sample() for _ in range(args.updates)]
            for agent in (batched, vmapped):  # warm-up
                rate(agent, batches[:2])
            a, b, ratio = interleaved(
                lambda x=batched, d=batches: rate(x, d),
                lambda x=vmapped, d=batches: rate(x, d),
                args.repeats,
            )
            print(f"| {algo} | {k} | {1e3 / a:.1f} | {1e3 / b:.1f} | {ratio:.3f}x |", flush=True)


if __name__ == "__main__":
    main()
