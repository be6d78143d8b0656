"""Speed of SAC, TD3 and PPO with the mask, as ratios measured in one process (issue: TD3 and PPO).

    OMP_PROC_BIND=true OMP_PLACES=cores python bench/bench_algos.py [--task cheetah-run] [--repeats 5]

For each algorithm: updates/s with ``mask=critic`` and (SAC, TD3) ``mask=madi`` vs ``mask=none``
(medians of interleaved repeats and of the per-repeat ratios; goal for the input mask >= 0.97),
then end-to-end training frames/s of a short real run with ``mask=critic``.
An update is one SAC step, one TD3 step (the actor every 2nd) or one PPO minibatch step.
"""

from __future__ import annotations

import argparse
import statistics

from common import agent_and_batches, end_to_end, timed

ALGOS = ("sac", "td3", "ppo")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--updates", type=int, default=100, help="updates per measurement")
    parser.add_argument("--e2e-frames", type=int, default=4000, help="frames of the end-to-end run")
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    args = parser.parse_args()
    for algo in args.algos:
        modes = ["none", "critic"] + ([] if algo == "ppo" else ["madi"])
        agents, sample = {}, None
        for mode in modes:
            agents[mode], batches = agent_and_batches(algo, mode, args.task)
            sample = sample or batches  # one replay for all: the same batches
        rates: dict[str, list[float]] = {m: [] for m in modes}
        for _ in range(args.repeats):
            for mode, agent in agents.items():
                rates[mode].append(timed(lambda: agent.update(sample()), args.updates))  # noqa: B023
        line = ", ".join(f"{m} {statistics.median(rates[m]):.1f}" for m in modes)
        ratios = ", ".join(
            f"{m}/none {statistics.median(a / b for a, b in zip(rates[m], rates['none'], strict=True)):.3f}"
            for m in modes[1:]
        )
        print(f"{algo}: updates/s {line}; {ratios} (goal for critic >= 0.97)")
    for algo in args.algos:
        frames = args.e2e_frames
        fps = end_to_end(algo, args.task, frames)
        detail = "" if algo == "ppo" else " after 1000 random warm-up frames, one update each"
        print(f"{algo}: end-to-end {fps:.1f} frames/s ({frames} frames{detail}, mask=critic)")


if __name__ == "__main__":
    main()
