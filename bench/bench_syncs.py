"""Host reads of tensors on the training hot path, counted: what would be a device sync on a GPU.

    python bench/bench_syncs.py [--algos sac td3 ppo] [--k 1] [--updates 400] [--log-interval 200]

Runs a short real training per algorithm (cheetah-run, ``mask=critic``, 20 + 20 distractors,
``batch_seeds`` = ``--k``) and counts every ``.item()``, ``.tolist()``, ``.cpu()``, ``.numpy()``,
``bool()``, ``float()`` and ``int()`` of a tensor made while the loop is inside an update
(``agent.update``), the replay sample, or the monitor's bookkeeping (``add_update``,
``after_batch``), split into the calls made between log rows and those made by a log row or an
evaluation itself (``monitor.log``, ``monitor.evaluate``: allowed there). The env and the
collector run on the CPU in every configuration and are not counted. On a CPU-only machine these
calls cost little; on CUDA each is a sync that stalls the update stream, so the target (issue 51)
is zero between log rows. Counting is by Python-level wrappers of those tensor methods, installed
in this process only.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
import tempfile
from collections import Counter
from pathlib import Path

import torch
from common import compose_config, cpu_model

from absmask_rl.run.train import build_experiment, run_experiment

READS = ("item", "tolist", "cpu", "numpy", "__bool__", "__float__", "__int__")
STATE = {"hot": 0, "row": 0}
COUNTS: Counter = Counter()


def counting(name: str, original):
    @functools.wraps(original)
    def read(self, *args, **kwargs):
        if STATE["hot"] or STATE["row"]:
            caller = sys._getframe(1)  # where the read is made: which line to fix
            site = f"{Path(caller.f_code.co_filename).name}:{caller.f_lineno}"
            COUNTS[("between rows" if not STATE["row"] else "log row / evaluation", name, site)] += 1
        return original(self, *args, **kwargs)

    return read


def marked(fn, key: str):
    @functools.wraps(fn)
    def call(*args, **kwargs):
        STATE[key] += 1
        try:
            return fn(*args, **kwargs)
        finally:
            STATE[key] -= 1

    return call


def measure(algo: str, k: int, updates: int, log_interval: int) -> tuple[Counter, int, int]:
    warm = 200
    overrides = [
        f"algo={algo}",
        "task=cheetah-run",
        "mask=critic",
        f"batch_seeds={k}",
        f"total_frames={warm + updates}",
        f"log_interval={log_interval}",
        f"eval.interval={warm + updates}",
        "eval.episodes=2",
        "eval.max_steps=50",
        "eval.probe=false",
        "logger=none",
    ]
    overrides += ["algo.frames_per_batch=100"] if algo == "ppo" else [f"algo.learning_starts={warm}"]
    with tempfile.TemporaryDirectory() as out:
        exp = build_experiment(compose_config(overrides), Path(out) / "run")
        exp.agent.update = marked(exp.agent.update, "hot")
        if exp.replay is not None:
            exp.replay.sample = marked(exp.replay.sample, "hot")
        for name in ("add_update", "after_batch"):
            setattr(exp.monitor, name, marked(getattr(exp.monitor, name), "hot"))
        for name in ("log", "evaluate"):
            setattr(exp.monitor, name, marked(getattr(exp.monitor, name), "row"))
        COUNTS.clear()
        run_experiment(exp)
        rows = len(range(log_interval, warm + updates + 1, log_interval))
        return Counter(COUNTS), rows, warm + updates


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--algos", nargs="+", default=["sac", "td3", "ppo"])
    parser.add_argument("--k", type=int, default=1)
    parser.add_argument("--updates", type=int, default=400)
    parser.add_argument("--log-interval", type=int, default=200)
    args = parser.parse_args()
    for name in READS:
        setattr(torch.Tensor, name, counting(name, getattr(torch.Tensor, name)))
    print(f"CPU: {cpu_model()}; torch {torch.__version__}; batch_seeds={args.k}")
    print(
        "| algo | frames (warm-up included) | log rows | host reads between log rows | per frame | by call |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for algo in args.algos:
        with contextlib.redirect_stderr(sys.stderr):
            counts, rows, frames = measure(algo, args.k, args.updates, args.log_interval)
        between = Counter()
        for (where, n, site), c in counts.items():
            if where == "between rows":
                between[f"{n} at {site}"] += c
        total = sum(between.values())
        kinds = ", ".join(f"{n} {c}" for n, c in between.most_common()) or "-"
        print(f"| {algo} | {frames} | {rows} | {total} | {total / frames:.2f} | {kinds} |")


if __name__ == "__main__":
    main()
