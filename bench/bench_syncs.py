"""Host reads of tensors on the training hot path, counted: what would be a device sync on a GPU.

    python bench/bench_syncs.py [--algos sac td3 ppo] [--k 1] [--updates 400] [--log-interval 200]
                                [--device cpu]

Runs a short real training per algorithm (cheetah-run, ``mask=critic``, 20 + 20 distractors,
``batch_seeds`` = ``--k``) and counts every ``.item()``, ``.tolist()``, ``.cpu()``, ``.numpy()``,
``bool()``, ``float()`` and ``int()`` of a tensor, by call site and by what the tensor is:

- *device data*: read inside an update (``agent.update``), or by the monitor's bookkeeping of the
  updates (``add_update``, the divergence check): the agent's tensors, on ``device`` in a CUDA
  run, where each read is a sync that stalls the update stream. The target (issue 51) is zero
  between log rows.
- *host data*: read inside the replay's sample or the monitor's handling of a collected batch
  (``after_batch`` outside the divergence check): the replay's storage and the collector's
  batches live on the CPU on every device (``storing_device="cpu"``, a CPU memory map), so these
  reads never wait for the device; counted to show they stay few.

A log row or an evaluation may read (``monitor.log``, ``monitor.evaluate``): counted apart. The
innermost marked call decides. On a CPU-only machine every tensor is on the CPU, so what a
tensor is comes from where it is read, not from its device. Counting is by Python-level wrappers
of those tensor methods, installed in this process only. With ``--device cuda`` the run trains on
the GPU and the syncs themselves are counted as well, by region and call site: PyTorch's
``torch.cuda.set_sync_debug_mode("warn")`` warns at every operation that waits for the device.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
import tempfile
import warnings
from collections import Counter
from pathlib import Path

import torch
from common import compose_config, cpu_model

from absmask_rl.run.train import build_experiment, run_experiment

READS = ("item", "tolist", "cpu", "numpy", "__bool__", "__float__", "__int__")
REGIONS: list[str] = []  # the marked calls the loop is inside, innermost last
COUNTS: Counter = Counter()


def counting(name: str, original):
    @functools.wraps(original)
    def read(self, *args, **kwargs):
        if REGIONS:
            caller = sys._getframe(1)  # where the read is made: which line to fix
            site = f"{Path(caller.f_code.co_filename).name}:{caller.f_lineno}"
            where = "row" if "row" in REGIONS else REGIONS[-1]
            COUNTS[(where, name, site)] += 1
        return original(self, *args, **kwargs)

    return read


def marked(fn, region: str):
    @functools.wraps(fn)
    def call(*args, **kwargs):
        REGIONS.append(region)
        try:
            return fn(*args, **kwargs)
        finally:
            REGIONS.pop()

    return call


def counting_syncs(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` while a CUDA run is measured: a sync warning is counted where the
    loop is (as a read is), any other warning shown as usual."""
    if "synchroniz" not in str(message):
        SHOW(message, category, filename, lineno, file, line)
        return
    where = "row" if "row" in REGIONS else (REGIONS[-1] if REGIONS else "collector")
    COUNTS[(where, SYNC, f"{Path(filename).name}:{lineno}")] += 1


SHOW = warnings.showwarning
SYNC = "cuda sync"


def measure(algo: str, k: int, updates: int, log_interval: int, device: str) -> tuple[Counter, int, int]:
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
        f"device={device}",
    ]
    overrides += ["algo.frames_per_batch=100"] if algo == "ppo" else [f"algo.learning_starts={warm}"]
    with tempfile.TemporaryDirectory() as out:
        exp = build_experiment(compose_config(overrides), Path(out) / "run")
        exp.agent.update = marked(exp.agent.update, "device")
        if exp.replay is not None:
            exp.replay.sample = marked(exp.replay.sample, "host")
        regions = {"add_update": "device", "_check_divergence": "device", "after_batch": "host"}
        regions.update(log="row", evaluate="row")
        for name, region in regions.items():
            setattr(exp.monitor, name, marked(getattr(exp.monitor, name), region))
        COUNTS.clear()
        if not device.startswith("cuda"):
            run_experiment(exp)
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("always")
                warnings.showwarning = counting_syncs
                torch.cuda.set_sync_debug_mode("warn")
                try:
                    run_experiment(exp)
                finally:
                    torch.cuda.set_sync_debug_mode("default")
        rows = len(range(log_interval, warm + updates + 1, log_interval))
        return Counter(COUNTS), rows, warm + updates


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--algos", nargs="+", default=["sac", "td3", "ppo"])
    parser.add_argument("--k", type=int, default=1)
    parser.add_argument("--updates", type=int, default=400)
    parser.add_argument("--log-interval", type=int, default=200)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (run.py's device=)")
    args = parser.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available on this machine")
    for name in READS:
        setattr(torch.Tensor, name, counting(name, getattr(torch.Tensor, name)))
    gpu = f"; GPU: {torch.cuda.get_device_name(args.device)}" if args.device.startswith("cuda") else ""
    print(f"CPU: {cpu_model()}{gpu}; torch {torch.__version__}; batch_seeds={args.k}")
    print(
        "| algo | frames (warm-up included) | log rows | device-data reads between log rows | by call "
        "| host-data reads (replay, collected batches) per frame | by call |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for algo in args.algos:
        with contextlib.redirect_stderr(sys.stderr):
            counts, rows, frames = measure(algo, args.k, args.updates, args.log_interval, args.device)
        cells = []
        for region in ("device", "host"):
            sites = Counter()
            for (where, n, site), c in counts.items():
                if where == region and n != SYNC:
                    sites[f"{n} at {site}"] += c
            total = sum(sites.values())
            cells.append(f"{total}" if region == "device" else f"{total / frames:.2f}")
            cells.append(", ".join(f"{n} {c}" for n, c in sites.most_common()) or "-")
        print(f"| {algo} | {frames} | {rows} | {' | '.join(cells)} |")
        syncs = Counter({(w, site): c for (w, n, site), c in counts.items() if n == SYNC and w != "row"})
        if args.device.startswith("cuda"):
            by_site = ", ".join(f"{w}: {site} {c}" for (w, site), c in syncs.most_common()) or "-"
            print(f"  CUDA syncs between log rows: {sum(syncs.values())} ({by_site})")


if __name__ == "__main__":
    main()
