"""How long ``run.py`` takes to answer before any training: ``--help``, an unknown key, a bad
group choice, a refused ``resume``, a bad value, a bad combination and a bad distractor option
(all before torch is imported: ``tests/test_startup.py`` checks that), each the median of
``--repeats`` fresh processes, in an empty directory.

    python bench/bench_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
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
    "unknown key (foo=1)": ["foo=1"],
    "bad choice (mask=criticc)": ["mask=criticc"],
    "resume=true, no job": ["resume=true"],
    "bad value (algo.gamma=abc)": ["algo.gamma=abc"],
    "bad combination (algo=ppo mask=madi)": ["algo=ppo", "mask=madi"],
    "bad option (distractors.bias_low=abc)": ["distractors.bias_low=abc"],
}


def seconds(args: list[str], cwd: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "run.py"), *args], cwd=cwd, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"CPU: {cpu_model()}; median of {args.repeats} processes")
    print("| command | seconds |\n| --- | --- |")
    with tempfile.TemporaryDirectory() as cwd:
        for name, argv in CASES.items():
            times = [seconds(argv, cwd) for _ in range(args.repeats)]
            print(
                f"| `python run.py {' '.join(argv)}` ({name}) | {statistics.median(times):.2f} |", flush=True
            )


if __name__ == "__main__":
    main()
