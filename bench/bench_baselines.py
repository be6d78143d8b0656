"""Update cost of the baselines against the input mask (``mask=critic``), measured in one process.

    OMP_PROC_BIND=true OMP_PLACES=cores python bench/bench_baselines.py [--task cheetah-run] [--repeats 5]

For SAC and TD3: updates/s of ``mask=critic`` and of every baseline on the same replay batches,
interleaved repeats, medians of the rates and of the per-repeat ratios to ``mask=critic`` (goal
for ``mask=stg``, ``mask=group_lasso`` and ``algo.layer_norm=true``: within 1.15x, i.e. a ratio
>= 0.87; DeepMDP and DBC, SAC only, are stated).
"""

from __future__ import annotations

import argparse
import statistics

from common import agent_and_batches, timed

BASELINES = {  # name -> (mask, overrides, algos)
    "critic": ("critic", (), ("sac", "td3")),
    "stg": ("critic", ("mask=stg",), ("sac", "td3")),
    "group_lasso": ("group_lasso", (), ("sac", "td3")),
    "layer_norm": ("critic", ("algo.layer_norm=true",), ("sac", "td3")),
    "deepmdp": ("none", ("aux=deepmdp",), ("sac",)),
    "dbc": ("none", ("aux=dbc",), ("sac",)),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--updates", type=int, default=100, help="updates per measurement")
    parser.add_argument("--algos", nargs="+", default=["sac", "td3"], choices=["sac", "td3"])
    args = parser.parse_args()
    for algo in args.algos:
        agents, sample = {}, None
        for name, (mode, overrides, algos) in BASELINES.items():
            if algo not in algos:
                continue
            agents[name], batches = agent_and_batches(algo, mode, args.task, overrides=overrides)
            sample = sample or batches  # one replay for all: the same batches
        rates: dict[str, list[float]] = {name: [] for name in agents}
        for _ in range(args.repeats):
            for name, agent in agents.items():
                rates[name].append(timed(lambda: agent.update(sample()), args.updates))  # noqa: B023
        line = ", ".join(f"{name} {statistics.median(r):.1f}" for name, r in rates.items())
        ratios = ", ".join(
            f"{name}/critic {statistics.median(a / b for a, b in zip(r, rates['critic'], strict=True)):.3f}"
            for name, r in rates.items()
            if name != "critic"
        )
        print(f"{algo}: updates/s {line}; {ratios}")


if __name__ == "__main__":
    main()
