"""Where one training frame's time goes, by phase, in a real run (issue 51's per-phase profile).

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_phases.py [--algo sac] [--k 1] [--frames 1000]

One ``run.py``-equivalent training (cheetah-run, ``mask=critic``, 20 + 20 distractors, fp32,
``batch_seeds`` = ``--k``), timed after its random warm-up. Each phase is the wall time spent
inside one call the loop makes, per training frame: the env step (physics, distractors and the
other transforms: ``step_and_maybe_reset``), the replay write (``add_steps``), the replay sample,
the update (``agent.update``), the bookkeeping (the monitor's ``add_update`` and
``after_batch``, evaluations and checkpoints excluded: they are rows, not frames); the rest of
the loop (the collector's own work and the policy's forward) is what remains of the total.
Timers are ``perf_counter`` wrappers installed in this process only (about a microsecond each).
"""

from __future__ import annotations

import argparse
import functools
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch
from common import compose_config, cpu_model

from absmask_rl.loops import training
from absmask_rl.run.train import build_experiment, run_experiment

SPENT: dict[str, float] = defaultdict(float)
STATE = {"on": False, "row": 0}


def timed(fn, phase: str):
    @functools.wraps(fn)
    def call(*args, **kwargs):
        if not STATE["on"] or STATE["row"]:
            return fn(*args, **kwargs)
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            SPENT[phase] += time.perf_counter() - start

    return call


def rows(fn):
    @functools.wraps(fn)
    def call(*args, **kwargs):
        STATE["row"] += 1
        try:
            return fn(*args, **kwargs)
        finally:
            STATE["row"] -= 1

    return call


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--algo", default="sac", choices=["sac", "td3"])
    parser.add_argument("--k", type=int, default=1)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=1000)
    args = parser.parse_args()
    overrides = [
        f"algo={args.algo}",
        "task=cheetah-run",
        "mask=critic",
        f"batch_seeds={args.k}",
        f"total_frames={args.warmup + args.frames}",
        f"algo.learning_starts={args.warmup}",
        f"eval.interval={args.warmup + args.frames}",
        "eval.episodes=1",
        "eval.probe=false",
        "logger=none",
    ]
    with tempfile.TemporaryDirectory() as out:
        exp = build_experiment(compose_config(overrides), Path(out) / "run")
        env = exp.train_env
        env.step_and_maybe_reset = timed(env.step_and_maybe_reset, "env step + transforms")
        training.add_steps = timed(training.add_steps, "replay write")
        exp.replay.sample = timed(exp.replay.sample, "replay sample")
        exp.agent.update = timed(exp.agent.update, "update")
        for name in ("add_update", "after_batch"):
            setattr(exp.monitor, name, timed(getattr(exp.monitor, name), "bookkeeping"))
        for name in ("evaluate", "log"):
            setattr(exp.monitor, name, rows(getattr(exp.monitor, name)))
        exp.monitor.checkpoint = rows(exp.monitor.checkpoint)
        start = {}
        update = exp.agent.update

        def first_update(*a, **kw):  # the clock starts at the first update: the warm-up is over
            if not STATE["on"]:
                STATE["on"], start["t"] = True, time.perf_counter()
            return update(*a, **kw)

        exp.agent.update = first_update
        end = {}
        finish = exp.monitor.finish

        def stop(*a, **kw):
            end["t"] = time.perf_counter()
            STATE["on"] = False
            return finish(*a, **kw)

        exp.monitor.finish = stop
        run_experiment(exp)
    total = end["t"] - start["t"]
    frames = args.frames
    print(f"CPU: {cpu_model()}; torch {torch.__version__}; threads {torch.get_num_threads()}; ")
    print(f"{args.algo}, batch_seeds={args.k}, {frames} training frames per seed after {args.warmup}")
    print(f"end to end: {frames * args.k / total:.1f} agent-frames/s\n")
    print("| phase | us per frame | share |")
    print("| --- | --- | --- |")
    for phase, spent in [
        *SPENT.items(),
        ("rest of the loop (collector, policy)", total - sum(SPENT.values())),
    ]:
        print(f"| {phase} | {1e6 * spent / frames:.0f} | {100 * spent / total:.1f} % |")
    print(f"| total | {1e6 * total / frames:.0f} | 100 % |")


if __name__ == "__main__":
    main()
