"""Aggregate metrics across tasks with rliable (Agarwal et al. 2021): IQM, median, mean and
optimality gap of the final returns normalised by 1000 (a DMC episode's maximum), with stratified
bootstrap confidence intervals, and the probability of improvement of every masked variant over
the full-input baseline (-D).

rliable takes a ``[runs, tasks]`` score matrix per variant; a variant's runs are its seeds present
in every one of its tasks (the others are left out, as in Figure 1). The probability of
improvement compares two variants on the tasks both have.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from rliable import library as rly
from rliable import metrics

from absmask_rl.report.results import Group

MAX_RETURN = 1000.0  # DMC rewards are in [0, 1] per step, 1000 steps per episode
METRICS = {
    "median": metrics.aggregate_median,
    "iqm": metrics.aggregate_iqm,
    "mean": metrics.aggregate_mean,
    "optimality_gap": metrics.aggregate_optimality_gap,
}
BASELINE = "D"


def _interval_estimates(scores: dict, func, reps: int, seed: int):
    """rliable's stratified bootstrap, seeded (its ``random_state`` is what rliable 1.2 passes on
    to ``arch``, which warns that the name will change; the warning is not for our users)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
        return rly.get_interval_estimates(scores, func, reps=reps, random_state=np.random.RandomState(seed))


def score_matrix(groups: Sequence[Group], tasks: Sequence[str] | None = None) -> np.ndarray:
    """``[seeds, tasks]`` final returns / 1000 of one variant's groups (one group per task),
    restricted to ``tasks`` (default: all of them) and to the seeds present in every one."""
    by_task = {g.task: g for g in groups}
    tasks = sorted(by_task) if tasks is None else list(tasks)
    seeds = sorted(set.intersection(*(set(by_task[t].seeds) for t in tasks)))
    if not seeds:
        raise ValueError(f"no seed is present in every task of {tasks}")
    return np.array(
        [
            [next(r for r in by_task[t].runs if r.seed == s).returns[-1] / MAX_RETURN for t in tasks]
            for s in seeds
        ]
    )


def aggregates(
    variants: dict[str, Sequence[Group]], baseline: str | None, reps: int = 2000, seed: int = 0
) -> list[dict[str, object]]:
    """One row per variant (key: its label, values: its groups, one per task): each metric's
    point estimate and 95 % stratified-bootstrap interval, the number of tasks and seeds, and for
    masked variants the probability of improvement over ``baseline`` (-D's label)."""
    scores = {v: score_matrix(gs) for v, gs in variants.items()}
    points, intervals = _interval_estimates(
        scores, lambda x: np.array([f(x) for f in METRICS.values()]), reps, seed
    )
    rows = []
    for v, gs in variants.items():
        runs = [r for g in gs for r in g.runs]
        row: dict[str, object] = {
            "variant": v,
            "tasks": scores[v].shape[1],
            "seeds": scores[v].shape[0],
            "diverged": f"{sum(r.diverged for r in runs)}/{len(runs)}",  # runs, over all its tasks
        }
        for i, name in enumerate(METRICS):
            row[name] = float(points[v][i])
            row[f"{name}_low"], row[f"{name}_high"] = (float(x) for x in intervals[v][:, i])
        row.update(improvement_over(v, gs, baseline, variants, reps, seed))
        rows.append(row)
    return rows


def improvement_over(
    variant: str,
    groups: Sequence[Group],
    baseline: str | None,
    variants: dict[str, Sequence[Group]],
    reps: int,
    seed: int,
) -> dict[str, float | None]:
    """``P(variant > baseline)`` on the tasks both have (rliable: the Mann-Whitney probability per
    task, averaged over tasks) with its stratified-bootstrap interval; ``None`` for the baseline
    itself, the oracle (no mask), or without a baseline."""
    empty = {
        "p_improvement_over_D": None,
        "p_improvement_over_D_low": None,
        "p_improvement_over_D_high": None,
    }
    if baseline is None or variant == baseline or groups[0].variant in (BASELINE, "O"):
        return empty
    tasks = sorted({g.task for g in groups} & {g.task for g in variants[baseline]})
    if not tasks:
        return empty
    pair = {"pair": [score_matrix(groups, tasks), score_matrix(variants[baseline], tasks)]}
    points, intervals = _interval_estimates(pair, metrics.probability_of_improvement, reps, seed)
    low, high = (float(x) for x in np.ravel(intervals["pair"]))
    return {
        "p_improvement_over_D": float(np.ravel(points["pair"])[0]),
        "p_improvement_over_D_low": low,
        "p_improvement_over_D_high": high,
    }


def markdown(algo: str, rows: list[dict[str, object]]) -> str:
    head = (
        "| algo | variant | tasks | seeds | diverged runs | IQM | median | mean | optimality gap | P(> -D) |"
    )
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def cell(r: dict, m: str) -> str:
        return "-" if r[m] is None else f"{r[m]:.3f} [{r[f'{m}_low']:.3f}, {r[f'{m}_high']:.3f}]"

    for r in rows:
        metrics_cells = [
            cell(r, m) for m in ("iqm", "median", "mean", "optimality_gap", "p_improvement_over_D")
        ]
        lines.append(
            "| "
            + " | ".join(
                [
                    algo,
                    str(r["variant"]),
                    str(r["tasks"]),
                    str(r["seeds"]),
                    str(r["diverged"]),
                    *metrics_cells,
                ]
            )
            + " |"
        )
    return "\n".join(lines) + "\n"
