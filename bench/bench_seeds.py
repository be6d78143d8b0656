"""Seed batches against single seeds and the plain-PyTorch anchor, end to end, on this machine.

    python bench/bench_seeds.py [--algo sac] [--task cheetah-run] [--frames 1000] [--warmup 1000]
                                [--ks 1 2 4 8] [--per-core 4 8] [--precision fp32] [--rounds 1]
                                [--skip-profile]

Every figure is training agent-frames/s: frames of all seeds together, one update per frame per
seed, after the random warm-up (``mask=critic``, 20 + 20 distractors), read from the runs' own
``train/frames_per_s`` logs. Runs are real ``run.py`` processes pinned with ``taskset``; "at the
same time" means the processes run concurrently, one per core, and their rates are added.

1. ``batch_seeds`` = K in one process using both cores (2 threads), for each ``--ks``; then two
   single-thread processes, one per core, with ``batch_seeds`` = each ``--per-core``;
2. one single-thread single-seed process per core, at the same time;
3. the plain-PyTorch loop (``bench/plain_sac.py``), one single-thread process per core, at once;
4. the paper protocol's 50-episode evaluation (``eval=paper``) vs raw dm_control stepping of the
   same 50,000 steps, in one process (median of interleaved repeats);
then each per-core configuration's share of the fp32 floor (its agent-frames/s per core times the
GFLOP of one seed's update, against a 1-thread ``bmm`` [8, 256, 256] measured in the same run on
core 0) and its ratio to the plain loop, the targets (best of 1 >= 2.0x of 2 and >= 1.5x of 3;
batch_seeds=1 >= 1.0x of the plain loop per core; 4 <= 2.0x) and a profile of the best
configuration's update.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import ROOT, agent_and_batches, compose_config, cpu_model

BENCH = Path(__file__).resolve().parent
ENV = {**os.environ, "WANDB_SILENT": "true", "HYDRA_FULL_ERROR": "1"}


def run_cmd(args: list[str], cores: str, threads: int) -> subprocess.Popen:
    env = {**ENV, "OMP_NUM_THREADS": str(threads)}
    return subprocess.Popen(
        ["taskset", "-c", cores, sys.executable, *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def stack_args(
    task: str, k: int, threads: int, warmup: int, frames: int, precision: str, out: Path, algo: str = "sac"
) -> list[str]:
    log_every = max(frames // 4, 1)
    return [
        str(ROOT / "run.py"),
        f"algo={algo}",
        f"task={task}",
        "mask=critic",
        f"batch_seeds={k}",
        f"num_threads={threads}",
        f"precision={precision}",
        f"total_frames={warmup + frames}",
        f"algo.learning_starts={warmup}",
        "eval=training",
        f"eval.interval={warmup + frames}",
        "logger=csv",
        f"log_interval={log_every}",
        f"hydra.run.dir={out}",
    ]


def training_rate(run_dir: Path, warmup: int, k: int) -> float:
    """Agent-frames/s over the logged intervals that lie wholly after the warm-up."""
    logs = sorted(run_dir.rglob("train/frames_per_s.csv"))[0]
    with open(logs) as f:
        rows = [(int(r[0]), float(r[1])) for r in csv.reader(f) if r and r[0].isdigit()]
    steps = [s for s, _ in rows]
    intervals = [(s - p, fps) for (s, fps), p in zip(rows, [0, *steps[:-1]], strict=True) if p >= warmup]
    frames = sum(n for n, _ in intervals)
    seconds = sum(n / fps for n, fps in intervals)
    return k * frames / seconds


def stack(jobs: list[tuple[int, str, int]], args: argparse.Namespace) -> list[float]:
    """Run ``(batch_seeds, cores, threads)`` jobs at the same time; their agent-frames/s."""
    with tempfile.TemporaryDirectory() as tmp:
        procs = []
        for i, (k, cores, threads) in enumerate(jobs):
            out = Path(tmp) / str(i)
            procs.append(
                (
                    run_cmd(
                        stack_args(
                            args.task, k, threads, args.warmup, args.frames, args.precision, out, args.algo
                        ),
                        cores,
                        threads,
                    ),
                    out,
                    k,
                )
            )
        rates = []
        for proc, out, k in procs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                raise RuntimeError(f"run.py failed:\n{err[-2000:]}")
            rates.append(training_rate(out, args.warmup, k))
        return rates


def plain(args: argparse.Namespace, cores: list[str]) -> list[float]:
    script = [str(BENCH / "plain_sac.py"), f"--task={args.task}", f"--frames={args.warmup + args.frames}"]
    script += [f"--learning-starts={args.warmup}", "--threads=1"]
    procs = [run_cmd(script, c, 1) for c in cores]
    rates = []
    for proc in procs:
        out, err = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"plain_sac.py failed:\n{err[-2000:]}")
        rates.append(json.loads(out.strip().splitlines()[-1])["train_frames_per_s"])
    return rates


def evaluation_vs_physics(task: str, repeats: int) -> tuple[float, float]:
    """Seconds of one ``eval=paper`` evaluation (50 episodes of 1000 steps in lockstep) and of raw
    dm_control ``env.step`` of the same 50,000 steps: the same sub-env seeds and initial states,
    replaying the actions the evaluation took (physics cost depends on the actions)."""
    from dm_control import suite

    from absmask_rl.envs.env import sub_env_seeds
    from absmask_rl.run.train import build_experiment

    cfg = compose_config([f"task={task}", "eval=paper", "logger=none", "total_frames=20000"])
    with tempfile.TemporaryDirectory() as tmp:
        exp = build_experiment(cfg, Path(tmp))
        evaluator, policy = exp.monitor.evaluator, exp.monitor.policy
        actions: list[np.ndarray] = []

        def recording(td):
            out = policy(td)
            actions.append(out["action"].numpy().astype(np.float64))
            return out

        recording.in_keys = policy.in_keys
        evaluator(recording)
        seeds = sub_env_seeds([exp.seeds[0].eval_env], cfg.eval.episodes)

        def ours() -> float:
            start = time.perf_counter()
            evaluator(policy)
            return time.perf_counter() - start

        def raw() -> float:
            envs = [suite.load(cfg.task.domain, cfg.task.task, task_kwargs={"random": s}) for s in seeds]
            for env in envs:  # as the evaluation env: reset at construction, then per evaluation
                env.reset()
                env.reset()
            start = time.perf_counter()
            for step_actions in actions:
                for env, action in zip(envs, step_actions, strict=True):
                    env.step(action)
            return time.perf_counter() - start

        ours_s, raw_s = [], []
        for _ in range(repeats):
            ours_s.append(ours())
            raw_s.append(raw())
        exp.monitor.bar.close()
        return statistics.median(ours_s), statistics.median(raw_s)


def profile_update(task: str, k: int, precision: str, threads: int, algo: str = "sac") -> str:
    """The ten costliest ops of ten batched updates, and the share outside them (Python, dispatch)."""
    from torch.profiler import ProfilerActivity, profile

    torch.set_num_threads(threads)
    agent, sample = agent_and_batches(
        algo, "critic", task, frames=1000, n_seeds=k, overrides=[f"precision={precision}"]
    )
    for _ in range(3):
        agent.update(sample())
    start = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(10):
            agent.update(sample())
    wall = (time.perf_counter() - start) / 10
    averages = prof.key_averages()
    aten = sum(e.self_cpu_time_total for e in averages if e.key.startswith("aten::")) / 10 / 1e6
    top = sorted((e for e in averages if e.key.startswith("aten::")), key=lambda e: -e.self_cpu_time_total)
    lines = [
        f"one batched update of {k} seeds ({precision}, {threads} threads, profiled): {wall * 1e3:.1f} ms"
    ]
    lines += [
        f"  {e.key:<28} {e.self_cpu_time_total / 10 / 1e3:7.2f} ms  ({e.count // 10} calls)" for e in top[:10]
    ]
    lines.append(
        f"  all aten ops {aten * 1e3:.1f} ms; outside them (Python, tensordict, dispatch) "
        f"{(wall - aten) * 1e3:.1f} ms"
    )
    return "\n".join(lines)


def fp32_floor(task: str, algo: str) -> tuple[float, float]:
    """``(GFLOP of one seed's update, 1-thread fp32 bmm [8, 256, 256] GFLOP/s)``, measured in this
    process pinned to core 0 with one thread (then restored): the floor a process per core is
    held against. The update's products are counted by ``FlopCounterMode`` on a real agent."""
    from torch.utils.flop_counter import FlopCounterMode

    threads, cores = torch.get_num_threads(), os.sched_getaffinity(0)
    torch.set_num_threads(1)
    os.sched_setaffinity(0, {0})
    try:
        agent, sample = agent_and_batches(algo, "critic", task, frames=1000)
        agent.update(sample())
        with FlopCounterMode(display=False) as counter:
            for _ in range(2):  # one TD3 actor cycle; SAC updates alike
                agent.update(sample())
        gflop = counter.get_total_flops() / 2 / 1e9
        a, b = torch.randn(8, 256, 256), torch.randn(8, 256, 256)
        rates = []
        for _ in range(7):
            start = time.perf_counter()
            for _ in range(50):
                torch.bmm(a, b)
            rates.append(50 * 2 * 8 * 256**3 / (time.perf_counter() - start) / 1e9)
        return gflop, statistics.median(rates)
    finally:
        torch.set_num_threads(threads)
        os.sched_setaffinity(0, cores)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--algo", default="sac", choices=["sac", "td3"], help="td3: no plain-loop anchor")
    parser.add_argument(
        "--frames", type=int, default=1000, help="training frames per seed, after the warm-up"
    )
    parser.add_argument("--warmup", type=int, default=1000, help="random warm-up frames (learning_starts)")
    parser.add_argument("--ks", type=int, nargs="+", default=[1, 2, 4, 8], help="batch_seeds of part 1")
    parser.add_argument(
        "--per-core", type=int, nargs="+", default=[4], help="batch_seeds of the two-process runs"
    )
    parser.add_argument("--precision", default="fp32", choices=["fp32", "bf16"])
    parser.add_argument("--eval-repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=1, help="interleaved repeats of parts 1-3 (medians)")
    parser.add_argument("--skip-profile", action="store_true")
    args = parser.parse_args()
    print(
        f"torch {torch.__version__}, {os.cpu_count()} cores, {args.algo}, task {args.task}, "
        f"precision {args.precision}, "
        f"{args.frames} training frames per seed after {args.warmup} warm-up frames"
    )
    print(f"CPU: {cpu_model()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")

    # Each measurement once per round, rounds interleaved; medians over rounds (this machine's
    # speed drifts between minutes, so a single pass can mislead by 10-20 %).
    measurements: dict[str, tuple[str, object]] = {}
    for k in args.ks:
        measurements[f"batch_seeds={k}, one process, 2 threads"] = (
            "1",
            lambda k=k: stack([(k, "0,1", 2)], args),
        )
    for k in args.per_core:
        measurements[f"batch_seeds={k}, two 1-thread processes"] = (
            "1",
            lambda k=k: stack([(k, "0", 1), (k, "1", 1)], args),
        )
    measurements["single seed, two 1-thread processes"] = (
        "2",
        lambda: stack([(1, "0", 1), (1, "1", 1)], args),
    )
    if args.algo == "sac":  # the plain loop is SAC
        measurements["plain PyTorch, two 1-thread processes"] = ("3", lambda: plain(args, ["0", "1"]))
    rounds: dict[str, list[list[float]]] = {name: [] for name in measurements}
    for r in range(args.rounds):
        for name, (part, measure) in measurements.items():
            rates = measure()
            rounds[name].append(rates)
            parts = " + ".join(f"{x:.1f}" for x in rates)
            print(f"round {r + 1}, {part}. {name}: {sum(rates):.1f} agent-frames/s ({parts})", flush=True)
    median = {name: statistics.median(sum(x) for x in rs) for name, rs in rounds.items()}
    print()
    for name, (part, _) in measurements.items():
        print(f"{part}. {name}: {median[name]:.1f} agent-frames/s (median of {args.rounds})")
    results = {name: v for name, v in median.items() if measurements[name][0] == "1"}
    singles = median["single seed, two 1-thread processes"]
    plains = median.get("plain PyTorch, two 1-thread processes")
    ours_s, raw_s = evaluation_vs_physics(args.task, args.eval_repeats)
    print(
        f"4. eval=paper evaluation {ours_s:.2f} s vs raw dm_control {raw_s:.2f} s: "
        f"{ours_s / raw_s:.2f}x (target <= 2.0)"
    )

    gflop, peak = fp32_floor(args.task, args.algo)
    print(f"fp32 floor: {gflop:.3f} GFLOP per seed update, 1-thread bmm [8, 256, 256] {peak:.1f} GFLOP/s")
    for name, rate in results.items():
        if "two 1-thread processes" in name:
            share = rate / 2 * gflop / peak
            line = f"  {name}: {100 * share:.0f} % of the fp32 floor per core"
            if plains is not None:
                line += f", {rate / plains:.2f}x the plain loop"
            print(line)

    best_name, best = max(results.items(), key=lambda kv: kv[1])
    print(f"\nbest of 1: {best_name}, {best:.1f} agent-frames/s")
    print(f"  vs 2 (single seeds, one per core): {best / singles:.2f}x (target >= 2.0)")
    if plains is not None:
        print(f"  vs 3 (plain PyTorch, one per core): {best / plains:.2f}x (target >= 1.5)")
        print(f"batch_seeds=1 vs plain PyTorch, per core: {singles / plains:.2f}x (target >= 1.0)")
    if not args.skip_profile:
        k = int(best_name.split("=")[1].split(",")[0])
        threads = 2 if "2 threads" in best_name else 1
        print("\n" + profile_update(args.task, k, args.precision, threads, args.algo))
        print("\n" + profile_update(args.task, 1, args.precision, 1, args.algo))


if __name__ == "__main__":
    main()
