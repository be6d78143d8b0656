"""Cost of a whole-experiment checkpoint with a full replay buffer (issue: preemption and resume).

    OMP_NUM_THREADS=1 taskset -c 0 python bench/bench_checkpoint.py [--task cheetah-run]
        [--batch-seeds 1] [--capacity 1000000] [--repeats 5] [--train-frames 300]

Builds the experiment ``run.py`` builds (SAC, ``mask=critic``, 20+20 distractors, default
evaluation) with a ``--capacity``-step replay buffer, memory-mapped in a job directory under
``--dir`` (default: a temporary directory in ``outputs/``, on the same disk as real runs; a
``tmpfs`` /tmp would flatter the numbers), fills it, then times ``--repeats`` checkpoints, each
after ``eval.interval`` new steps have been written into the buffer as a run would between two
evaluations. It prints:

- write time of one checkpoint (median, max) and what it writes: each seed's ``checkpoint.pt``,
  ``job_state.pt`` (with the replay's kept next observations), and the replay's metadata, each
  ``fsync``-ed, and the buffer's pages written since the last checkpoint flushed to disk; the
  buffer itself (its size on disk is printed too) is never rewritten;
- the part of it the replay checksums take (the blocks written since the last checkpoint), and
  what checksumming the whole buffer at once costs;
- the time a resumed run takes to load the checkpoint and reopen the buffer, and to verify the
  buffer against the checksums (every row);
- the share of wall time the checkpoint costs at the default interval: one checkpoint against
  ``eval.interval`` training frames (timed here: collector steps with one update each, from the
  full buffer) plus one evaluation (timed here too).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from absmask_rl.loops.replay import STORED_KEYS, add_steps, make_replay_buffer  # noqa: E402
from absmask_rl.loops.training import make_collector  # noqa: E402
from absmask_rl.run import checkpoint  # noqa: E402
from absmask_rl.run.train import build_experiment  # noqa: E402
from bench.common import ROOT, compose_config  # noqa: E402


def du(path: Path) -> int:
    """Bytes allocated on disk under ``path`` (the replay's files are reserved whole when created)."""
    return sum(p.stat().st_blocks * 512 for p in path.rglob("*") if p.is_file())


def written_per_checkpoint(job: Path, run_dirs: list[Path]) -> dict[str, int]:
    replay = job / checkpoint.REPLAY_DIR
    return {
        "checkpoint.pt (each seed)": (run_dirs[0] / checkpoint.CHECKPOINT).stat().st_size,
        "job_state.pt": (job / checkpoint.JOB_STATE).stat().st_size,
        "replay metadata": sum(
            p.stat().st_size for p in replay.rglob("*") if p.is_file() and p.suffix != ".memmap"
        ),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="cheetah-run")
    p.add_argument("--batch-seeds", type=int, default=1)
    p.add_argument("--capacity", type=int, default=1_000_000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--train-frames", type=int, default=300, help="frames timed to price the interval")
    p.add_argument("--dir", type=Path, default=ROOT / "outputs")
    args = p.parse_args()

    cfg = compose_config(
        [
            "algo=sac",
            "mask=critic",
            f"task={args.task}",
            "logger=none",
            f"total_frames={args.capacity}",
            f"algo.buffer_size={args.capacity}",
            f"batch_seeds={args.batch_seeds}",
        ]
    )
    interval, k = cfg.eval.interval, args.batch_seeds
    args.dir.mkdir(parents=True, exist_ok=True)
    job = Path(tempfile.mkdtemp(prefix="bench_checkpoint_", dir=args.dir))
    exp = None
    try:
        exp = build_experiment(cfg, job)
        with torch.no_grad():
            chunk = exp.train_env.rollout(1000, exp.agent.policy, break_when_any_done=False)
        chunk = chunk.select(*STORED_KEYS)  # [K, 1000]
        start = time.perf_counter()
        while len(exp.replay) < args.capacity:
            add_steps(exp.replay, chunk[:, : args.capacity - len(exp.replay)])
        fill = time.perf_counter() - start
        print(
            f"{args.task}, batch_seeds={k}: replay of {len(exp.replay):,} steps x {k} seeds "
            f"filled in {fill:.1f} s ({args.capacity * k / fill:,.0f} transitions/s)"
        )

        start = time.perf_counter()
        exp.replay.storage.checksum_state()  # the first checkpoint's checksums: every block
        first = time.perf_counter() - start
        times, sums = [], []
        for _ in range(args.repeats):
            for _ in range(interval // chunk.shape[-1]):  # what a run writes between two checkpoints
                add_steps(exp.replay, chunk)
            start = time.perf_counter()
            exp.replay.storage.checksum_state()  # what save() does first; timed apart
            sums.append(time.perf_counter() - start)
            checkpoint.save(exp, len(exp.replay))
            times.append(time.perf_counter() - start)
        median = statistics.median(times)
        ms = f"median {median * 1e3:.1f} ms, max {max(times) * 1e3:.1f} ms"
        print(f"checkpoint write: {ms} ({args.repeats} runs)")
        print(
            f"  of which replay checksums of the rows written since the last one: median "
            f"{statistics.median(sums) * 1e3:.1f} ms (all {len(exp.replay):,} rows at once: {first:.2f} s)"
        )
        for name, size in written_per_checkpoint(job, exp.run_dirs).items():
            print(f"  writes {name}: {size / 1e3:,.1f} KB")
        on_disk = du(job / checkpoint.REPLAY_DIR) / 1e9
        print(f"  replay on disk (reserved at creation, never written by a checkpoint): {on_disk:.2f} GB")
        start = time.perf_counter()
        state, _ = checkpoint.load(job, exp.run_dirs)
        replay = make_replay_buffer(
            cfg.algo,
            cfg.total_frames,
            exp.replay.sampler.generators,
            job / checkpoint.REPLAY_DIR,
            fresh=False,
        )
        replay.loads(job / checkpoint.REPLAY_DIR)
        replay.storage.load_kept_state(state["replay"]["kept"])
        assert len(replay) == state["replay"]["len"]
        print(f"resume: checkpoint and replay loaded in {time.perf_counter() - start:.2f} s")
        start = time.perf_counter()
        replay.storage.checksums.load_state_dict(state["replay"]["checksums"])
        bad = replay.storage.verify_checksums(window=0)
        assert not bad, bad
        verified = time.perf_counter() - start
        print(f"resume: replay verified ({len(replay):,} rows x {k} seeds) in {verified:.2f} s")

        exp.agent.policy.warmup = False
        collector = make_collector(cfg, exp.train_env, exp.agent.policy, k, args.train_frames + 1)
        frames, start = 0, None
        for data in collector:
            add_steps(exp.replay, data)
            exp.agent.update(exp.replay.sample())
            if start is None:  # the first frame warms up
                start = time.perf_counter()
            else:
                frames += data.shape[-1]
        per_frame = (time.perf_counter() - start) / frames
        collector.shutdown()
        start = time.perf_counter()
        exp.monitor.evaluator(exp.agent.actor)
        evaluation = time.perf_counter() - start

        between = interval * per_frame + evaluation
        print(
            f"training: {1 / per_frame:.1f} frames/s per seed batch ({frames} frames timed); "
            f"one evaluation ({cfg.eval.episodes} episodes x {k} seeds): {evaluation:.1f} s"
        )
        print(
            f"every {interval:,} frames: {between:.0f} s of training and evaluation, {median:.2f} s of "
            f"checkpoint -> {100 * median / (between + median):.3f} % of wall time (goal < 0.1 %)"
        )
    finally:
        if exp is not None:
            exp.monitor.bar.close()
        shutil.rmtree(job, ignore_errors=True)


if __name__ == "__main__":
    main()
