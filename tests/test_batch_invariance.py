"""A seed in a batch is the experiment it would be alone, for every algorithm and method in its
default config: seed 5 trained as the second seed of ``seed=4 batch_seeds=2`` writes the
``evaluations.csv`` (returns and gates) that ``seed=5`` alone writes.

Nothing random is switched off (TD3's target smoothing, SAC's sampling, the stochastic gates'
noise, DBC's pairs, PPO's minibatches all at their defaults); only the budget, the networks' width
and the evaluation's length are small. The batch seeds the global generator from seed 4 and the
lone run from seed 5, so a draw from it anywhere in training would show here.

Tolerance: the batch's matrix products have another shape than the lone seed's (``[2, B, n]``
against ``[1, B, n]``), which may round differently; over a few hundred updates that drifts the
returns and gates by float rounding, far below what a draw of another seed's noise does. Gates
(and the other learned columns) agree to rtol 1e-4, atol 1e-4. A return is a policy's episode
outcome, which a rounding-level change of the weights can move further where returns are near
zero (cheetah-run at 50 steps: an AMD EPYC (AVX-512) moved ``sac/critic_ln``'s last mean return
by 7e-4 of 0.033, while its gates agreed to 4e-6): each return agrees to 1e-4, or differs by less
than a tenth of how far the batch's other seed is from the lone one at that evaluation (another
seed's noise moves it 2e-2 to 6e-2 there; a seed that leaked into another moves it as much).

The lone run is also compared with the references of this CPU kind written before the change
under test (:mod:`tests.method_results`): a refactor of the methods changes no result."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from absmask_rl.run.train import build_experiment, run_experiment
from tests.conftest import compose_config
from tests.method_results import machine, reference

COMMON = [
    "task=cheetah-run",  # dense rewards: returns that differ between seeds from the first evaluation
    "eval=default",
    "eval.interval=250",
    "eval.episodes=2",
    "eval.max_steps=50",
    "log_interval=250",
    "logger=none",
]
ALGOS = {
    "sac": ["algo=sac", "total_frames=500", "algo.learning_starts=250", "algo.batch_size=32"],
    "td3": ["algo=td3", "total_frames=500", "algo.learning_starts=250", "algo.batch_size=32"],
    "ppo": ["algo=ppo", "total_frames=500", "algo.frames_per_batch=250", "algo.num_minibatches=2"],
}
METHODS = {  # name -> overrides, and the algorithms it runs with
    "none": (["mask=none"], ("sac", "td3", "ppo")),
    "critic": (["mask=critic"], ("sac", "td3", "ppo")),
    "actor": (["mask=actor"], ("sac", "td3", "ppo")),
    "separate": (["mask=separate"], ("sac", "td3", "ppo")),
    "shared": (["mask=shared"], ("sac", "td3", "ppo")),
    "madi": (["mask=madi", "mask.hidden_sizes=[16]"], ("sac", "td3")),
    "stg": (["mask=stg"], ("sac", "td3")),
    "group_lasso": (["mask=group_lasso"], ("sac", "td3")),
    "group_lasso_weighted": (["mask=group_lasso", "mask.scale=std"], ("sac", "td3")),
    "layer_norm": (["+method=layer_norm"], ("sac", "td3")),
    "critic_ln": (["+method=critic_ln"], ("sac", "td3")),
    "deepmdp": (["+method=deepmdp", "aux.hidden_sizes=[32]", "aux.model_hidden=32"], ("sac",)),
    "dbc": (["+method=dbc", "aux.hidden_sizes=[32]", "aux.model_hidden=32"], ("sac",)),
}
CASES = [(algo, method) for method, (_, algos) in METHODS.items() for algo in algos]


def evaluations(run_dir: Path) -> list[dict[str, float]]:
    with open(run_dir / "evaluations.csv") as f:
        return [{k: float(v) for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(f)]


RETURNS = ("return_mean", "return_std", "return_min", "return_max")


def run(overrides: list[str], out: Path) -> Path:
    run_experiment(build_experiment(compose_config(overrides), out))
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "method"), CASES)
def test_seed_5_in_a_batch_equals_seed_5_alone(tmp_path, algo, method):
    overrides = [*COMMON, *ALGOS[algo], "algo.hidden_sizes=[32,32]", *METHODS[method][0]]
    run([*overrides, "seed=4", "batch_seeds=2"], tmp_path / "b")
    run([*overrides, "seed=5"], tmp_path / "alone")
    batched, alone = evaluations(tmp_path / "b" / "seed5"), evaluations(tmp_path / "alone")
    other = evaluations(tmp_path / "b" / "seed4")
    assert len(batched) == len(alone) >= 2 and batched[0].keys() == alone[0].keys()
    assert any(k.startswith("alpha/") for k in alone[0]) == (method not in ("none", "layer_norm"))
    for a, b, o in zip(batched, alone, other, strict=True):
        learned = {k: v for k, v in a.items() if k not in RETURNS}
        assert learned == pytest.approx({k: b[k] for k in learned}, rel=1e-4, abs=1e-4)
        seeds_apart = max(abs(o[k] - b[k]) for k in RETURNS)
        for k in RETURNS:
            drift = abs(a[k] - b[k])
            assert drift <= 1e-4 + 1e-4 * abs(b[k]) or drift < 0.1 * seeds_apart, (k, a[k], b[k], o[k])
    assert other != alone  # another seed: other numbers (the tolerance is far below the difference)


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "method"), CASES)
def test_seed_5_alone_gives_the_references(tmp_path, algo, method):
    """The lone run is the one the code gave before the change under test, on this CPU kind."""
    expected = reference(algo, method)
    if expected is None:
        pytest.skip(
            f"no method references for this CPU kind ({machine()}): python -m tests.method_results --write"
        )
    overrides = [*COMMON, *ALGOS[algo], "algo.hidden_sizes=[32,32]", *METHODS[method][0], "seed=5"]
    alone = evaluations(run(overrides, tmp_path / "alone"))
    assert len(alone) == len(expected)
    for a, b in zip(alone, expected, strict=True):
        # the per-group gate means (schema 6) are derived from the gates the references hold
        assert {k for k in a.keys() - b.keys() if not k.startswith("alpha_mean/")} == set()
        assert {k: a[k] for k in b} == pytest.approx(b, rel=1e-4, abs=1e-4)
