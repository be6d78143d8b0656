"""Every built-in method gives the ``evaluations.csv`` it gave before the method protocol
(``absmask_rl.methods``): the references in ``tests/fixtures/method_results.json`` were written by
the code before the refactor, on a fixed seed, with every case of the batch-invariance test
(:mod:`tests.test_batch_invariance`: each algorithm with each method it supports, default
configs, small budgets).

The references are this project's arithmetic on one CPU (rounding differs between CPU kernels):
on another machine, regenerate them from a commit before the change under test with
``python -m tests.test_method_results --write`` and compare after it. rtol 1e-4, atol 1e-4."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import pytest

from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config
from tests.test_batch_invariance import ALGOS, CASES, COMMON, METHODS, evaluations

REFERENCES = Path(__file__).parent / "fixtures" / "method_results.json"


def overrides(algo: str, method: str) -> list[str]:
    return [*COMMON, *ALGOS[algo], "algo.hidden_sizes=[32,32]", *METHODS[method][0], "seed=5"]


def run_case(algo: str, method: str, out: Path) -> list[dict[str, float]]:
    run_experiment(build_experiment(compose_config(overrides(algo, method)), out))
    return evaluations(out)


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "method"), CASES)
def test_method_gives_its_reference_evaluations(tmp_path, algo, method):
    reference = json.loads(REFERENCES.read_text())[f"{algo}/{method}"]
    got = run_case(algo, method, tmp_path)
    assert len(got) == len(reference) >= 2 and got[0].keys() == reference[0].keys()
    for a, b in zip(got, reference, strict=True):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-4)


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    import torch

    torch.set_num_threads(1)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for algo, method in CASES:
            results[f"{algo}/{method}"] = run_case(algo, method, Path(tmp) / f"{algo}-{method}")
            print(algo, method, results[f"{algo}/{method}"][-1].get("return_mean"), flush=True)
    REFERENCES.write_text(json.dumps(results, indent=1) + "\n")
