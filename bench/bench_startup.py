"""How long ``run.py`` takes to answer before any training: ``--help``, an unknown key, a bad
group choice, a refused ``resume``, a bad value, a bad combination and a bad distractor option
(all before torch is imported: ``tests/test_startup.py`` checks that), and a whole 10-frame run
to its ``summary.json`` (every import, the env, the agent, one evaluation and the checkpoint: what
each launch pays before its first frame), each the median of ``--repeats`` fresh processes, in an
empty directory: wall and CPU seconds.

    python bench/bench_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import cpu_model

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "--help": ["--help"],
    "a budget as 1e4 (total_frames=1e4 algo.gamma=abc)": ["total_frames=1e4", "algo.gamma=abc"],
    "unknown key (foo=1)": ["foo=1"],
    "bad choice (mask=criticc)": ["mask=criticc"],
    "resume=true, no job": ["resume=true"],
    "bad value (algo.gamma=abc)": ["algo.gamma=abc"],
    "bad combination (algo=ppo mask=madi)": ["algo=ppo", "mask=madi"],
    "bad option (distractors.bias_low=abc)": ["distractors.bias_low=abc"],
    "a 10-frame run to its summary": [
        *("total_frames=10", "eval.interval=10", "eval.episodes=1", "eval.max_steps=5"),
        *("algo.learning_starts=5", "algo.batch_size=5", "logger=csv", "hydra.run.dir=job", "overwrite=true"),
    ],
}


def seconds(args: list[str], cwd: str) -> tuple[float, float]:
    """Wall and CPU seconds (user + system, the process and its children) of one ``run.py``."""
    before, start = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "run.py"), *args], cwd=cwd, capture_output=True)
    wall, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"CPU: {cpu_model()}; median of {args.repeats} processes")
    print("| command | wall s | CPU s |\n| --- | --- | --- |")
    with tempfile.TemporaryDirectory() as cwd:
        for name, argv in CASES.items():
            wall, cpu = zip(*(seconds(argv, cwd) for _ in range(args.repeats)), strict=True)
            median = f"{statistics.median(wall):.2f} | {statistics.median(cpu):.2f}"
            print(f"| `python run.py {' '.join(argv)}` ({name}) | {median} |", flush=True)


if __name__ == "__main__":
    main()
