"""Where one training frame's time goes, by phase, in a real run (issue 51's per-phase profile).

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_phases.py [--algo sac] [--k 1] [--frames 1000]
                                                               [--device cpu]

One ``run.py``-equivalent training (cheetah-run, ``mask=critic``, 20 + 20 distractors, fp32,
``batch_seeds`` = ``--k``), timed after its random warm-up. Each phase is the wall time spent
inside one call the loop makes, per training frame, exclusive of the timed calls inside it: the
env step (physics, distractors and the other transforms: ``step_and_maybe_reset``), the policy's
forward (acting), the replay write (``add_steps``), the replay sample, the update
(``agent.update``), the bookkeeping (the monitor's ``add_update`` and ``after_batch``); log rows,
evaluations and checkpoints are rows, not frames, and are left out of the table (their total is
printed above it). The rest of the loop is the collector's own work. Timers are ``perf_counter``
wrappers installed in this process only (about a microsecond each). With ``--device cuda`` every
timer synchronizes the device first, so a phase is charged the GPU work it launched (and the
run pays a sync per phase that it does not pay otherwise).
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
STATE = {"on": False}
ROWS = "rows"
CUDA: list[str] = []  # the device under --device cuda


def sync() -> None:
    """Wait for the device's queued work (``--device cuda``); nothing on the CPU."""
    if CUDA:
        torch.cuda.synchronize(CUDA[0])


STACK: list[list] = []  # [phase, time it started or resumed]: the innermost phase is charged


def timed(fn, phase: str):
    """``fn`` with its wall time charged to ``phase``, exclusive of the timed calls it makes (an
    evaluation inside ``after_batch`` is charged to the evaluation, not the bookkeeping)."""

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if not STATE["on"]:
            return fn(*args, **kwargs)
        sync()
        now = time.perf_counter()
        if STACK:
            SPENT[STACK[-1][0]] += now - STACK[-1][1]
        STACK.append([phase, now])
        try:
            return fn(*args, **kwargs)
        finally:
            sync()
            now = time.perf_counter()
            SPENT[phase] += now - STACK.pop()[1]
            if STACK:
                STACK[-1][1] = now

    return call


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--algo", default="sac", choices=["sac", "td3"])
    parser.add_argument("--k", type=int, default=1)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (run.py's device=)")
    args = parser.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available on this machine")
    if args.device.startswith("cuda"):
        CUDA.append(args.device)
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
        f"device={args.device}",
    ]
    with tempfile.TemporaryDirectory() as out:
        exp = build_experiment(compose_config(overrides), Path(out) / "run")
        env, monitor = exp.train_env, exp.monitor
        env.step_and_maybe_reset = timed(env.step_and_maybe_reset, "env step + transforms")
        exp.agent.policy.forward = timed(exp.agent.policy.forward, "policy (acting)")
        training.add_steps = timed(training.add_steps, "replay write")
        exp.replay.sample = timed(exp.replay.sample, "replay sample")
        exp.agent.update = timed(exp.agent.update, "update")
        for name in ("add_update", "after_batch"):
            setattr(monitor, name, timed(getattr(monitor, name), "bookkeeping"))
        for name in ("evaluate", "log", "checkpoint"):  # rows, not frames: reported apart
            setattr(monitor, name, timed(getattr(monitor, name), ROWS))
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
    rows = SPENT.pop(ROWS, 0.0)
    per_frame = total - rows
    print(f"rows (log rows, evaluations, checkpoints), left out below: {rows:.2f} s\n")
    print("| phase | us per frame | share |")
    print("| --- | --- | --- |")
    rest = ("rest of the loop (the collector's own work)", per_frame - sum(SPENT.values()))
    for phase, spent in [*SPENT.items(), rest]:
        print(f"| {phase} | {1e6 * spent / frames:.0f} | {100 * spent / per_frame:.1f} % |")
    print(f"| total | {1e6 * per_frame / frames:.0f} ({frames * args.k / per_frame:.1f} agent-frames/s) | |")


if __name__ == "__main__":
    main()
