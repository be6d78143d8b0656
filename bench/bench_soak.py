"""Soak benchmark: real training runs long enough to see drift in memory, disk and speed.

One ``run.py`` per core, each pinned with ``taskset`` and one thread, as the README recommends
(default: cheetah-run, ``batch_seeds=8``, ``mask=critic``, 20 + 20 distractors, evaluation every
10k frames). The processes differ only in ``log_interval`` (default 1000 and 5000: the default and
the interval that once took a 24 GB machine down), so the same run also shows that memory does not
depend on it. Every ``--interval`` seconds it samples, per process: the frame (its progress bar),
the resident set split into anonymous memory (the heap: what a leak grows) and file-backed pages
(mostly the memory-mapped replay buffer, which grows with it by design and is reclaimable page
cache), the replay buffer's bytes on disk (allocated blocks: all reserved when the buffer is
created, so the series must stay flat) and frames/s. At the end it stops the
runs (SIGTERM: they checkpoint) and reports per process, after the random warm-up: the slope of
each memory series in MB per 10k frames (least squares, ± twice its standard error; for the heap
also over the second half of the samples, after it has reached its working size), replay bytes
per transition and seed of its capacity, frames/s in the first vs the last quarter of the samples, and the
peak resident set.

    python bench/bench_soak.py                       # ~20 min, two processes
    python bench/bench_soak.py --minutes 5 --log-intervals 1000 --out soak.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROGRESS = re.compile(r"(\d+)/(\d+) \[")


@dataclass
class Soak:
    log_interval: int
    core: int
    job: Path
    stderr: Path
    proc: subprocess.Popen | None = None
    samples: list[dict] = field(default_factory=list)


def status_kb(pid: int) -> dict[str, int]:
    """``VmRSS``, ``VmHWM``, ``RssAnon``, ``RssFile`` of ``/proc/<pid>/status``, in kB."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM", "RssAnon", "RssFile", "RssShmem"):
            out[key] = int(value.split()[0])
    return out


def disk_bytes(root: Path) -> int:
    """Allocated bytes of every file below ``root`` (what ``du`` counts)."""
    return sum(p.stat().st_blocks * 512 for p in root.rglob("*") if p.is_file()) if root.exists() else 0


def frame(stderr: Path) -> int:
    found = PROGRESS.findall(stderr.read_text(errors="replace")[-4000:])
    return int(found[-1][0]) if found else 0


def slope(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """Least-squares slope and twice its standard error (about a 95 % interval: "within noise"
    when the interval holds 0)."""
    if len(xs) < 3:
        return float("nan"), float("nan")
    fit = statistics.linear_regression(xs, ys)
    residuals = [y - (fit.slope * x + fit.intercept) for x, y in zip(xs, ys, strict=True)]
    mean = statistics.fmean(xs)
    spread = sum((x - mean) ** 2 for x in xs)
    se = (sum(r * r for r in residuals) / (len(xs) - 2) / spread) ** 0.5 if spread else float("nan")
    return fit.slope, 2 * se


def start(soak: Soak, args: argparse.Namespace) -> None:
    cmd = [
        "taskset",
        "-c",
        str(soak.core),
        sys.executable,
        str(ROOT / "run.py"),
        f"task={args.task}",
        "mask=critic",
        f"batch_seeds={args.batch_seeds}",
        "num_threads=1",
        f"precision={args.precision}",
        *([f"algo.learning_starts={args.learning_starts}"] if args.learning_starts else []),  # 0: PPO
        f"log_interval={soak.log_interval}",
        "logger=csv",
        f"hydra.run.dir={soak.job}",
        *args.overrides,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_SILENT": "true"}
    soak.proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=open(soak.stderr, "w")
    )  # noqa: SIM115


def sample(soak: Soak, t0: float) -> None:
    if soak.proc.poll() is not None:
        raise RuntimeError(f"log_interval={soak.log_interval}: the run ended early; see {soak.stderr}")
    mem = status_kb(soak.proc.pid)
    soak.samples.append(
        {
            "t": time.monotonic() - t0,
            "frame": frame(soak.stderr),
            "rss_mb": mem["VmRSS"] / 1024,
            "peak_rss_mb": mem["VmHWM"] / 1024,
            "anon_mb": mem["RssAnon"] / 1024,
            "file_mb": (mem["RssFile"] + mem.get("RssShmem", 0)) / 1024,
            "replay_mb": disk_bytes(soak.job / "replay") / 2**20,
        }
    )


def summarise(soak: Soak, args: argparse.Namespace) -> dict:
    trained = [s for s in soak.samples if s["frame"] > args.learning_starts]
    frames = [s["frame"] for s in trained]
    per10k = {}
    for key in ("rss_mb", "anon_mb", "file_mb", "replay_mb"):
        b, err = slope(frames, [s[key] for s in trained])
        per10k[key] = {"slope": b * 10_000, "two_se": err * 10_000}
    # The heap grows to its working size early (allocator pools, the first evaluation's buffers):
    # a leak shows as growth in the second half too.
    half = trained[len(trained) // 2 :]
    b, err = slope([s["frame"] for s in half], [s["anon_mb"] for s in half])
    per10k["anon_mb_second_half"] = {"slope": b * 10_000, "two_se": err * 10_000}
    fps = [
        (b["frame"] - a["frame"]) / (b["t"] - a["t"])
        for a, b in zip(trained, trained[1:], strict=False)
        if b["t"] > a["t"]
    ]
    quarter = max(len(fps) // 4, 1)
    first, last = statistics.mean(fps[:quarter]) if fps else 0, statistics.mean(fps[-quarter:]) if fps else 0
    last_sample = soak.samples[-1]
    meta = soak.job / "replay" / "storage" / "meta.json"  # its blocks are reserved at creation
    slots = math.prod(json.loads(meta.read_text())["shape"]) if meta.exists() else 0
    return {
        "log_interval": soak.log_interval,
        "frames_per_seed": last_sample["frame"],
        "samples_after_warmup": len(trained),
        "mb_per_10k_frames": per10k,
        "replay_bytes_per_transition": last_sample["replay_mb"] * 2**20 / slots if slots else None,
        "frames_per_s_per_seed": {
            "first_quarter": first,
            "last_quarter": last,
            "change": (last - first) / first if first else None,
        },
        "peak_rss_mb": max(s["peak_rss_mb"] for s in soak.samples),
    }


def table(results: list[dict]) -> str:
    lines = [
        "| `log_interval` | frames/seed | RSS MB/10k fr | anon MB/10k fr | anon, 2nd half | "
        "file-backed MB/10k fr | replay MB/10k fr | replay B/transition | fr/s first -> last quarter | "
        "peak RSS MB |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        m, f = r["mb_per_10k_frames"], r["frames_per_s_per_seed"]
        keys = ("rss_mb", "anon_mb", "anon_mb_second_half", "file_mb", "replay_mb")  # slope ± 2 SE
        rss, anon, late, file, replay = (f"{m[k]['slope']:.1f} ± {m[k]['two_se']:.1f}" for k in keys)
        lines.append(
            f"| {r['log_interval']} | {r['frames_per_seed']} | {rss} | {anon} | {late} | "
            f"{file} | {replay} | {r['replay_bytes_per_transition'] or 0:.0f} | "
            f"{f['first_quarter']:.2f} -> {f['last_quarter']:.2f} ({100 * (f['change'] or 0):+.1f} %) | "
            f"{r['peak_rss_mb']:.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=20.0)
    parser.add_argument("--interval", type=float, default=60.0, help="seconds between samples")
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--batch-seeds", type=int, default=8)
    parser.add_argument("--precision", default="fp32")
    parser.add_argument("--learning-starts", type=int, default=2000, help="0 for algo=ppo (no warm-up)")
    parser.add_argument("--log-intervals", type=int, nargs="+", default=[1000, 5000], help="one process each")
    parser.add_argument("--out", type=Path, help="write the samples and the summary as JSON")
    parser.add_argument("overrides", nargs="*", help="more run.py overrides")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory(prefix="soak_") as tmp:
        soaks = [
            Soak(li, cores[i % len(cores)], Path(tmp) / f"li{li}", Path(tmp) / f"li{li}.log")
            for i, li in enumerate(args.log_intervals)
        ]
        for s in soaks:
            start(s, args)
        t0 = time.monotonic()
        try:
            while time.monotonic() - t0 < args.minutes * 60:
                time.sleep(args.interval)
                for s in soaks:
                    sample(s, t0)
                print(
                    f"{(time.monotonic() - t0) / 60:5.1f} min  "
                    + "  ".join(
                        f"[li={s.log_interval}] frame {s.samples[-1]['frame']} "
                        f"rss {s.samples[-1]['rss_mb']:.0f} (anon {s.samples[-1]['anon_mb']:.0f}) MB "
                        f"replay {s.samples[-1]['replay_mb']:.0f} MB"
                        for s in soaks
                    ),
                    flush=True,
                )
        finally:
            for s in soaks:
                if s.proc.poll() is None:
                    s.proc.send_signal(signal.SIGTERM)
            for s in soaks:
                s.proc.wait(timeout=300)
        results = [summarise(s, args) for s in soaks]
    print(table(results))
    if args.out:
        args.out.write_text(
            json.dumps(
                {
                    "args": vars(args) | {"out": str(args.out)},
                    "results": results,
                    "samples": {s.log_interval: s.samples for s in soaks},
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
