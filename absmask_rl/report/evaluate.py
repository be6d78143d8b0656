"""Evaluate trained agents again from their checkpoints: ``absmask-evaluate DIR [DIR ...]`` (or
``python evaluate.py`` in a checkout).

Every job directory below the given ones (a single run, or a batch whose seeds are evaluated
together in one lockstep env, as in training) is rebuilt from its ``config.yaml`` and latest
checkpoint. By default each run's latest evaluation is run again under its own protocol and draw,
which reproduces that ``evaluations.csv`` row exactly (the table says whether it does).
``--probe`` adds the distractor-shift conditions, the policy's swap sensitivity to the distractors
and the input sensitivity of the policy and critics per input group
(:mod:`absmask_rl.report.probe`). Results: a table on stdout and ``<run dir>/evaluate/evaluation.json``
per seed. Exit codes: 0 done; 2 a directory without a readable checkpoint, from an older schema,
or a frame not kept (one line naming it; among several jobs the others are still evaluated and
the skipped ones listed). A run's ``summary.json`` is not read, so a missing or empty one (what a
crash or a full disk can leave) does not stop its evaluation.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import sys
from pathlib import Path

import torch
from scipy import stats

from absmask_rl.envs.distractors.family import family_name
from absmask_rl.evaluation.evaluator import EpisodeRecorder
from absmask_rl.report.probe import run_probe
from absmask_rl.report.saved_runs import LoadedAgent, SavedRunError, find_jobs, load_agent, load_job
from absmask_rl.run import jobs
from absmask_rl.run.checkpoint import CheckpointError
from absmask_rl.run.config import device_error
from absmask_rl.run.train import flush_subnormals

SCHEMA_VERSION = 1


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dirs", nargs="+", type=Path, help="run, job or sweep directories")
    parser.add_argument(
        "--episodes", type=int, default=None, help="per seed (default: the run's eval.episodes)"
    )
    parser.add_argument(
        "--frame", type=int, default=None, help="the checkpoint's frame (only the latest is kept)"
    )
    parser.add_argument("--probe", action="store_true", help="distractor shifts and the policy's sensitivity")
    parser.add_argument("--factors", type=float, nargs="+", default=[2.0, 5.0], help="range scale factors")
    parser.add_argument("--seed", type=int, default=0, help="seeds the probe's distractor draws")
    parser.add_argument("--device", default=None, help="default: the run's device")
    parser.add_argument("--video", action="store_true", help="an mp4 of each seed's first episode")
    parser.add_argument("--video-every", type=int, default=2, help="render every k-th step")
    parser.add_argument("--video-size", type=int, nargs=2, default=[240, 320], metavar=("H", "W"))
    args = parser.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if any(f <= 0 for f in args.factors):
        parser.error(f"--factors must be > 0, got {args.factors}")
    if args.video_every < 1 or min(args.video_size) < 1:
        parser.error(f"--video-every, --video-size must be >= 1, got {args.video_every}, {args.video_size}")
    problem = None if args.device is None else device_error(args.device)
    if problem:
        parser.error(f"--device={args.device!r} is invalid: {problem}")
    return args


def interval(returns: torch.Tensor) -> list[float]:
    """95 % Student-t interval of the mean over episodes (NaN for one episode)."""
    r = returns.double()
    if r.numel() < 2:
        return [math.nan, math.nan]
    mean, sem = r.mean().item(), (r.std() / math.sqrt(r.numel())).item()
    if sem == 0:
        return [mean, mean]
    low, high = stats.t.interval(0.95, r.numel() - 1, loc=mean, scale=sem)
    return [float(low), float(high)]


def matches(run_dir: Path, frame: int, returns: torch.Tensor) -> bool | None:
    """Whether ``returns`` are the episodes of ``run_dir``'s last ``evaluations.csv`` row at
    ``frame`` (``None`` without one): mean, std, min and max equal to the bit, as
    ``RunRecords.add_evaluation`` computed them."""
    with open(run_dir / "evaluations.csv") as f:
        rows = [r for r in csv.DictReader(f) if int(r["frame"]) == frame]
    if not rows:
        return None
    r = returns.double()
    got = [r.mean().item(), r.std(unbiased=False).item(), r.min().item(), r.max().item()]
    saved = [float(rows[-1][c]) for c in ("return_mean", "return_std", "return_min", "return_max")]
    return got == saved and int(rows[-1]["episodes"]) == r.numel()


def evaluate_job(loaded: LoadedAgent, args: argparse.Namespace, command: str) -> list[dict]:
    job = loaded.job
    sensitivity, input_sensitivity = None, [None] * len(job.seeds)
    recorder = None
    if args.video:  # the first evaluation below: the run's own one when it can be run again
        first = [k * loaded.cfg.eval.episodes for k in range(len(job.seeds))]
        recorder = EpisodeRecorder(loaded.eval_env, first, args.video_every, *args.video_size, once=True)
        loaded.evaluator.recorder = recorder
    if args.probe:
        generator = torch.Generator().manual_seed(args.seed)
        returns, sensitivity, input_sensitivity = run_probe(loaded, args.factors, generator)
    elif loaded.own_protocol:
        start = job.job_state["evaluator"]["start_state"]
        returns = {"own": loaded.evaluator(loaded.policy, start_state=start)}
    else:
        returns = {"eval": loaded.evaluator(loaded.policy)}
    results = []
    for k, (run_dir, seed) in enumerate(zip(job.run_dirs, job.seeds, strict=True)):
        conditions = {
            name: {"returns": r[k].tolist(), "mean": r[k].double().mean().item(), "ci95": interval(r[k])}
            for name, r in returns.items()
        }
        result = {
            "schema_version": SCHEMA_VERSION,
            "command": command,
            "run_dir": str(run_dir),
            "algo": job.cfg.algo.name,
            "task": job.cfg.task.name,
            "mask": job.cfg.mask.mode,
            "distractors": family_name(job.cfg.distractors),
            "seed": seed,
            "checkpoint_frame": job.frame,
            "episodes": loaded.cfg.eval.episodes,
            "conditions": conditions,
            "matches_evaluations_csv": matches(run_dir, job.frame, returns["own"][k])
            if "own" in returns
            else None,
            "factors": list(args.factors) if args.probe else None,
            "probe_seed": args.seed if args.probe else None,
            "sensitivity": None if sensitivity is None else {n: v[k] for n, v in sensitivity.items()},
            "input_sensitivity": input_sensitivity[k],
        }
        out = run_dir / "evaluate"
        out.mkdir(exist_ok=True)
        if recorder is not None:
            recorded = next(iter(returns))
            episode = returns[recorded][k, 0].item()
            name = f"episode_{recorded}_frame{job.frame}_return{episode:.1f}.mp4"
            result["video"] = str(recorder.write(k, out / name))
        jobs.write_text(out / "evaluation.json", json.dumps(result, indent=2) + "\n")
        results.append(result)
    return results


def shown(run_dir: str) -> str:
    """``run_dir`` as the user can paste it here: relative to the working directory when inside it."""
    relative = os.path.relpath(run_dir)
    return run_dir if relative.startswith("..") else relative


def print_table(results: list[dict]) -> None:
    """One row per run and condition; the run column as wide as its longest name (never cut)."""
    width = max([len("run"), *(len(shown(r["run_dir"])) for r in results)])
    print(f"{'run':<{width}} {'frame':>8} {'condition':<11} {'mean':>9}  {'95% CI':<21} {'note'}")
    for r in results:
        for name, c in r["conditions"].items():
            lo, hi = c["ci95"]
            note = ""
            if name == "own" and r["matches_evaluations_csv"] is not None:
                note = "= evaluations.csv" if r["matches_evaluations_csv"] else "DIFFERS from evaluations.csv"
            run, frame = shown(r["run_dir"]), r["checkpoint_frame"]
            ci = f"{'n/a (1 episode)':<20}" if math.isnan(lo) else f"[{lo:8.2f}, {hi:8.2f}]"
            print(f"{run:<{width}} {frame:>8} {name:<11} {c['mean']:>9.2f}  {ci} {note}")
        if r["sensitivity"] is not None:
            s = r["sensitivity"]
            print(
                f"{'':<{width}} {'':>8} sensitivity to distractors {s['relative']:.4f} (distractor "
                f"{s['distractor']:.4f} / task {s['task']:.4f})"
            )
        if r.get("input_sensitivity") is not None:
            ratio = r["input_sensitivity"]["policy"]["ratio"]
            parts = ", ".join(f"{g} {v:.3f}" for g, v in ratio.items() if v is not None)
            print(f"{'':<{width}} {'':>8} input sensitivity per unit spread, vs relevant: {parts}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    flush_subnormals()  # as run.py trains: the policies evaluate with the same arithmetic
    command = shlex.join(["absmask-evaluate", *(sys.argv[1:] if argv is None else argv)])
    try:
        found = find_jobs(args.dirs)
    except SavedRunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    pending, skipped = [], []
    for d in found:  # what a crash can leave (a missing config, a corrupt checkpoint) skips that job
        try:
            job = load_job(d, args.frame)
        except (SavedRunError, CheckpointError, OSError, ValueError) as e:
            skipped.append(f"{d}: {e}")
            continue
        problem = None if args.device is not None else device_error(str(job.cfg.device))
        if problem:  # a run trained on a GPU, evaluated on a machine without one
            device = job.cfg.device
            skipped.append(f"{d}: the run's device={device!r} is invalid here: {problem} (give --device cpu)")
        else:
            pending.append(job)
    for line in skipped:
        print(f"error: skipped {line}", file=sys.stderr)
    if not pending:
        return 2
    results = []
    for job in pending:
        loaded = load_agent(job, args.episodes, args.device)
        try:
            results += evaluate_job(loaded, args, command)
        finally:
            loaded.close()
    print_table(results)
    if skipped:
        print(f"{len(skipped)} of {len(found)} jobs skipped (listed above)", file=sys.stderr)
    return 2 if skipped else 0
