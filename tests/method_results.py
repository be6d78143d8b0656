"""The references of "a refactor changes no result": every built-in method's ``evaluations.csv``
on a fixed seed (seed 5 alone, every case of :mod:`tests.test_batch_invariance`: each algorithm
with each method it supports, default configs, small budgets), in
``tests/fixtures/method_results.json``, first written by the code before the method protocol
(which reproduced them), rewritten when a change is meant to move a method's results (the
scale-aware group lasso) or adds a case (``critic_ln``). The batch-invariance test compares its
lone seed-5 run with them (rtol 1e-4, atol 1e-4).

They are this project's arithmetic on one CPU (rounding differs between CPU kernels, and over a
few hundred updates it drifts past the tolerance), so they are compared only on the machine kind
that wrote them (its CPU model, torch's CPU capability and torch's version, recorded with them):
on another machine, write them from a commit before the change under test with
``python -m tests.method_results --write``, then run the batch-invariance test after it. A new
case is added to the file by ``--add`` (on the machine kind that wrote it)."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import torch

from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

REFERENCES = Path(__file__).parent / "fixtures" / "method_results.json"


def overrides(algo: str, method: str) -> list[str]:
    from tests.test_batch_invariance import ALGOS, COMMON, METHODS

    return [*COMMON, *ALGOS[algo], "algo.hidden_sizes=[32,32]", *METHODS[method][0], "seed=5"]


def run_case(algo: str, method: str, out: Path) -> list[dict[str, float]]:
    from tests.test_batch_invariance import evaluations

    run_experiment(build_experiment(compose_config(overrides(algo, method)), out))
    return evaluations(out)


MACHINE = "_machine"


def machine() -> dict[str, str]:
    """What the references' arithmetic depends on: the CPU model, torch's CPU capability, torch."""
    model = next(
        (line.split(":", 1)[1].strip() for line in _cpuinfo() if line.startswith("model name")), "unknown"
    )
    return {"cpu": model, "capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__}


def _cpuinfo() -> list[str]:
    try:
        return Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return []


def reference(algo: str, method: str) -> list[dict[str, float]] | None:
    """The case's reference rows, or ``None`` on a machine of another kind than the one that
    wrote them (see the module docstring)."""
    data = json.loads(REFERENCES.read_text())
    if data.get(MACHINE) != machine():
        return None
    return data[f"{algo}/{method}"]


if __name__ == "__main__" and sys.argv[1:] in (["--write"], ["--add"]):
    # --add: only the cases the file lacks (a new method or option), on the machine kind that
    # wrote the others; --write: every case, from scratch.
    torch.set_num_threads(1)
    results: dict = {MACHINE: machine()}
    if sys.argv[1] == "--add":
        results = json.loads(REFERENCES.read_text())
        if results.get(MACHINE) != machine():
            sys.exit(
                f"the references were written on {results.get(MACHINE)}, this is {machine()}: use --write"
            )
    with tempfile.TemporaryDirectory() as tmp:
        from tests.test_batch_invariance import CASES

        for algo, method in CASES:
            if f"{algo}/{method}" in results:
                continue
            results[f"{algo}/{method}"] = run_case(algo, method, Path(tmp) / f"{algo}-{method}")
            print(algo, method, results[f"{algo}/{method}"][-1].get("return_mean"), flush=True)
    REFERENCES.write_text(json.dumps(results, indent=1) + "\n")
