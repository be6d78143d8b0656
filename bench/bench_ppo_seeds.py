"""PPO seed batches against single seeds, end to end, one single-thread process per core.

    python bench/bench_ppo_seeds.py [--task cheetah-run] [--ks 1 4 8] [--rollouts 3] [--rounds 2]

For each ``batch_seeds`` K of ``--ks``: two ``run.py`` processes at the same time, one per core
(``taskset``, one thread each), ``algo=ppo`` with the paper's settings (``mask=shared``, 20 + 20
distractors, rollouts of 2,000 frames, 10 epochs of 40 minibatches); the figure is agent-frames/s
(frames of all seeds of both processes, read from the runs' own ``train/frames_per_s`` logs) over
``--rollouts`` rollouts after a first one that is not counted (start-up). K = 1 is the single-seed
baseline; the ratio of each K to it is the speed-up a seed batch buys per core. Rounds are
interleaved and the medians reported (this machine drifts 10-20 % between minutes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from pathlib import Path

import torch
from bench_seeds import run_cmd, training_rate
from common import ROOT

ROLLOUT = 2000  # algo.frames_per_batch of conf/algo/ppo.yaml


def ppo_args(task: str, k: int, rollouts: int, out: Path) -> list[str]:
    total = ROLLOUT * (rollouts + 1)
    return [
        str(ROOT / "run.py"),
        "algo=ppo",
        f"task={task}",
        f"batch_seeds={k}",
        "num_threads=1",
        f"total_frames={total}",
        f"eval.interval={total}",
        "logger=csv",
        f"log_interval={ROLLOUT}",
        f"hydra.run.dir={out}",
    ]


def per_core(task: str, k: int, rollouts: int) -> list[float]:
    """Agent-frames/s of two ``batch_seeds=k`` processes, one per core, run at the same time."""
    with tempfile.TemporaryDirectory() as tmp:
        procs = [
            (run_cmd(ppo_args(task, k, rollouts, Path(tmp) / core), core, 1), Path(tmp) / core)
            for core in ("0", "1")
        ]
        rates = []
        for proc, out in procs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                raise RuntimeError(f"run.py failed:\n{err[-2000:]}")
            rates.append(training_rate(out, ROLLOUT, k))
        return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--ks", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--rollouts", type=int, default=3, help="measured rollouts per run, after one")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {os.cpu_count()} cores, ppo, {args.task}, {args.rollouts} rollouts")
    rounds: dict[int, list[float]] = {k: [] for k in args.ks}
    for r in range(args.rounds):
        for k in args.ks:
            rates = per_core(args.task, k, args.rollouts)
            rounds[k].append(sum(rates))
            print(f"round {r + 1}, batch_seeds={k} x2 processes: {sum(rates):.1f} agent-frames/s", flush=True)
    median = {k: statistics.median(v) for k, v in rounds.items()}
    base = median.get(1)
    print("\n| configuration | agent-frames/s (both cores) | per core | vs single seeds |")
    print("| --- | --- | --- | --- |")
    for k, rate in median.items():
        ratio = f"{rate / base:.2f}x" if base else "-"
        name = "single seed x2 processes" if k == 1 else f"`batch_seeds={k}` x2 processes"
        print(f"| {name} | {rate:.0f} | {rate / 2:.0f} | {ratio} |")


if __name__ == "__main__":
    main()
