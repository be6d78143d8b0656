"""Speed of SAC, TD3 and PPO with the mask, as ratios measured in one process (issue: TD3 and PPO).

    OMP_PROC_BIND=true OMP_PLACES=cores python bench/bench_algos.py [--task cheetah-run] [--repeats 5]

For each algorithm: updates/s with ``mask=critic`` vs ``mask=none`` (median of interleaved repeats;
goal >= 0.97), then end-to-end training frames/s of a short real run with ``mask=critic``.
An update is one SAC step, one TD3 step (the actor every 2nd) or one PPO minibatch step.
"""

from __future__ import annotations

import argparse

from common import agent_and_batches, end_to_end, interleaved, timed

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
        masked, sample = agent_and_batches(algo, "critic", args.task)
        plain, _ = agent_and_batches(algo, "none", args.task)
        a, b, r = interleaved(
            lambda: timed(lambda: masked.update(sample()), args.updates),  # noqa: B023
            lambda: timed(lambda: plain.update(sample()), args.updates),  # noqa: B023
            args.repeats,
        )
        print(f"{algo}: updates/s mask=critic {a:.1f}, none {b:.1f}, ratio {r:.3f} (goal >= 0.97)")
    for algo in args.algos:
        frames = args.e2e_frames
        fps = end_to_end(algo, args.task, frames)
        detail = "" if algo == "ppo" else " after 1000 random warm-up frames, one update each"
        print(f"{algo}: end-to-end {fps:.1f} frames/s ({frames} frames{detail}, mask=critic)")


if __name__ == "__main__":
    main()
