"""The references of "a refactor changes no result": every built-in method's ``evaluations.csv``
on a fixed seed (seed 5 alone, every case of :mod:`tests.test_batch_invariance`: each algorithm
with each method it supports, default configs, small budgets), one file per CPU kind in
``tests/fixtures/method_results/``, each first written by the code before the method protocol (or,
for a kind added later, by the commit before the change under test), rewritten when a change is
meant to move a method's results (the scale-aware group lasso) or adds a case (``critic_ln``).
:func:`tests.test_batch_invariance.test_seed_5_alone_gives_the_references` compares the lone
seed-5 run with them (rtol 1e-4, atol 1e-4).

They are this project's arithmetic on one CPU kind (rounding differs between CPU kernels, and over
a few hundred updates it drifts past any tolerance that would still tell a changed result), so
each file records the kind that wrote it (its CPU model, torch's CPU capability and torch's
version) and is compared only there; a machine of a kind without a file says so with
``pytest.skip``. On a new kind, write its file from a commit before the change under test with
``python -m tests.method_results --write``, then run the test after it. A new case is added to
this kind's file by ``--add``."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import torch

from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config

REFERENCES = Path(__file__).parent / "fixtures" / "method_results"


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


def kind_file(kind: dict[str, str]) -> Path:
    """This kind's file: its CPU model and capability, e.g. ``amd-epyc-avx512.json``."""
    slug = "-".join(f"{kind['cpu']} {kind['capability']}".lower().replace("(r)", "").split())
    return REFERENCES / f"{slug.replace('processor-', '')}.json"


def references() -> dict | None:
    """This machine kind's references (``None``: none were written on this kind)."""
    for path in sorted(REFERENCES.glob("*.json")):
        data = json.loads(path.read_text())
        if data.get(MACHINE) == machine():
            return data
    return None


def reference(algo: str, method: str) -> list[dict[str, float]] | None:
    """The case's reference rows on this machine kind, or ``None`` where there are none (see the
    module docstring)."""
    data = references()
    return None if data is None else data[f"{algo}/{method}"]


if __name__ == "__main__" and sys.argv[1:] in (["--write"], ["--add"]):
    # --add: only the cases this kind's file lacks (a new method or option); --write: every case of
    # this kind, from scratch.
    torch.set_num_threads(1)
    results: dict = {MACHINE: machine()}
    if sys.argv[1] == "--add":
        results = references()
        if results is None:
            sys.exit(f"no references were written on {machine()}: use --write")
    with tempfile.TemporaryDirectory() as tmp:
        from tests.test_batch_invariance import CASES

        for algo, method in CASES:
            if f"{algo}/{method}" in results:
                continue
            results[f"{algo}/{method}"] = run_case(algo, method, Path(tmp) / f"{algo}-{method}")
            print(algo, method, results[f"{algo}/{method}"][-1].get("return_mean"), flush=True)
    kind_file(machine()).write_text(json.dumps(results, indent=1) + "\n")
