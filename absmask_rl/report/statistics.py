"""The statistics and tables of the report: curves on a common frame grid, means over seeds with
bootstrap confidence intervals, the paper's task-averaged curves (§5.1, Figure 1), the per-group
table of returns and gate AUROC, the rliable aggregates over tasks and the robustness table of
``evaluate.py --probe``; each table as CSV rows and as Markdown.

Why a bootstrap over seeds: the paper reports the mean over seeds with a 95 % confidence band;
with 5-10 seeds a percentile bootstrap makes no normality assumption. It is hand-written with
numpy (resample seeds with replacement, the 2.5 and 97.5 percentiles of the resampled means) so a
test can recompute it exactly, and seeded so a report is reproducible.

**Returns table** (:func:`group_rows`): per (algo, task, variant, setting; its distractor family
named), the final and best evaluation return and the gate AUROC, each as the mean over seeds with
its 95 % bootstrap interval, and how many of its seeds diverged (they are in the means: the returns
of their frozen policies).

**Aggregates** (:func:`aggregates`) across tasks with rliable (Agarwal et al. 2021): IQM, median,
mean and optimality gap of the final returns normalised by 1000 (a DMC episode's maximum), with
stratified bootstrap confidence intervals, and the probability of improvement of every masked
variant over the full-input baseline (-D). rliable takes a ``[runs, tasks]`` score matrix per
variant; a variant's runs are its seeds present in every one of its tasks (the others are left
out, as in Figure 1). The probability of improvement compares two variants on the tasks both have.

**Robustness** (:func:`robustness_rows`), from ``evaluate.py --probe`` (``evaluate/evaluation.json``
in a run directory): per (algo, task, variant, setting) the mean return under each distractor
condition and the policy's sensitivity to the distractors, mean over seeds with a 95 % bootstrap
interval (:mod:`absmask_rl.report.probe` defines the conditions).
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rliable import library as rly
from rliable import metrics

from absmask_rl.report.results import Group, Run

CONFIDENCE = 0.95
MAX_RETURN = 1000.0  # DMC rewards are in [0, 1] per step, 1000 steps per episode
METRICS = {
    "median": metrics.aggregate_median,
    "iqm": metrics.aggregate_iqm,
    "mean": metrics.aggregate_mean,
    "optimality_gap": metrics.aggregate_optimality_gap,
}
BASELINE = "D"
COLUMNS = ("algo", "task", "variant", "family", "setting", "seeds", "diverged")
RUN_METRICS = ("final_return", "best_return", "gate_auroc")
ROBUSTNESS_COLUMNS = COLUMNS[:-1]


@dataclass
class Band:
    """Mean over seeds and its confidence interval, per grid point (or a scalar)."""

    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n_seeds: int


def bootstrap(samples: np.ndarray, resamples: int = 2000, seed: int = 0) -> Band:
    """``samples``: ``[n_seeds, ...]``. The mean over seeds and the percentile-bootstrap 95 %
    interval of it (one seed: the interval is the value)."""
    samples = np.asarray(samples, dtype=float)
    n = samples.shape[0]
    if n == 0:
        raise ValueError("no seeds to average")
    rng = np.random.default_rng(seed)
    means = samples[rng.integers(0, n, size=(resamples, n))].mean(1)
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(means, [tail, 100 - tail], axis=0)
    return Band(samples.mean(0), low, high, n)


def interval(values: Sequence[float]) -> tuple[float, float, float]:
    """``(mean, low, high)`` of :func:`bootstrap` over scalar values, as floats."""
    band = bootstrap(np.array(values, dtype=float))
    return float(band.mean), float(band.low), float(band.high)


def common_grid(runs: Sequence[Run]) -> np.ndarray:
    """The evaluation frames shared by ``runs``: their own frames when they all have the same
    ones (the usual case: one setting, one schedule); otherwise as many evenly spaced frames as
    the longest run has evaluations, between the latest first and the earliest last evaluation
    (no extrapolation), on which each curve is linearly interpolated (:func:`on_grid`)."""
    first = runs[0].frames
    if all(np.array_equal(r.frames, first) for r in runs):
        return first.astype(float)
    start = max(float(r.frames[0]) for r in runs)
    stop = min(float(r.frames[-1]) for r in runs)
    if stop < start:
        raise ValueError("the runs' evaluations do not overlap in frames")
    return np.linspace(start, stop, max(len(r.frames) for r in runs))


def on_grid(run: Run, grid: np.ndarray, values: np.ndarray | None = None) -> np.ndarray:
    """``values`` (default: the run's returns; ``[n_evaluations, ...]``) linearly interpolated on
    ``grid``."""
    values = run.returns if values is None else values
    flat = values.reshape(len(run.frames), -1)
    out = np.stack([np.interp(grid, run.frames, flat[:, j]) for j in range(flat.shape[1])], -1)
    return out.reshape(len(grid), *values.shape[1:])


def task_curve(group: Group, grid: np.ndarray) -> Band:
    """One task's return curve: mean over the group's seeds, with its band."""
    return bootstrap(np.stack([on_grid(r, grid) for r in group.runs]))


def common_seeds(groups: Sequence[Group]) -> list[int]:
    """The seeds present in every one of ``groups`` (a variant's tasks), sorted."""
    seeds = sorted(set.intersection(*(set(g.seeds) for g in groups)))
    if not seeds:
        raise ValueError(f"no seed is present in every task of {sorted(g.task for g in groups)}")
    return seeds


def task_averaged(groups: Sequence[Group], grid: np.ndarray) -> tuple[Band, list[int]]:
    """Figure 1's curve of one variant: each seed's return averaged over the tasks, then the mean
    over seeds with its band. Only seeds present in every task count (returned)."""
    seeds = common_seeds(groups)
    per_seed = [np.mean([on_grid(g.run(s), grid) for g in groups], axis=0) for s in seeds]
    return bootstrap(np.stack(per_seed)), seeds


def run_metrics(run: Run) -> dict[str, float | None]:
    """A run's final return (its last evaluation), best return (its best evaluation), and the
    AUROC of its final gates (mean over its masks, e.g. ``separate``'s two; None without a mask)."""
    aurocs = [v for v in run.summary.get("gate_auroc", {}).values() if v is not None]
    return {
        "final_return": float(run.returns[-1]),
        "best_return": float(run.returns.max()),
        "gate_auroc": float(np.mean(aurocs)) if aurocs else None,
    }


def with_interval(row: dict[str, object], name: str, values: Sequence[float]) -> None:
    """``row[name]``, ``row[name_low]``, ``row[name_high]``: :func:`interval` (None without values)."""
    cells = interval(values) if len(values) else (None, None, None)
    row[name], row[f"{name}_low"], row[f"{name}_high"] = cells


def _diverged(runs: Sequence[Run]) -> str:
    return f"{sum(r.diverged for r in runs)}/{len(runs)}"


def _key_columns(g: Group, columns: Sequence[str]) -> dict[str, object]:
    values = (g.algo, g.task, g.variant, g.family, g.setting + 1, len(g.runs), _diverged(g.runs))
    return dict(zip(columns, values, strict=False))


def group_rows(groups: Sequence[Group]) -> list[dict[str, object]]:
    """One row per group: mean, low and high of every metric over its seeds."""
    rows = []
    for g in groups:
        row = _key_columns(g, COLUMNS)
        per_run = [run_metrics(r) for r in g.runs]
        for metric in RUN_METRICS:
            with_interval(row, metric, [m[metric] for m in per_run if m[metric] is not None])
        rows.append(row)
    return rows


def _interval_estimates(scores: dict, func, reps: int, seed: int):
    """rliable's stratified bootstrap, seeded. rliable 1.2 draws its resamples from numpy's global
    generator (``np.random.choice`` in ``StratifiedBootstrap.update_indices``) whatever its
    ``random_state`` says, so the global generator is seeded for the call and given back its state
    after it: a report is reproducible and leaves the caller's random numbers as they were.
    ``random_state`` is still passed (rliable hands it to ``arch``, which warns that the name will
    change; the warning is not for our users)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            return rly.get_interval_estimates(
                scores, func, reps=reps, random_state=np.random.RandomState(seed)
            )
    finally:
        np.random.set_state(state)


def score_matrix(groups: Sequence[Group], tasks: Sequence[str] | None = None) -> np.ndarray:
    """``[seeds, tasks]`` final returns / 1000 of one variant's groups (one group per task),
    restricted to ``tasks`` (default: all of them) and to the seeds present in every one."""
    by_task = {g.task: g for g in groups}
    chosen = [by_task[t] for t in (sorted(by_task) if tasks is None else tasks)]
    return np.array([[g.run(s).returns[-1] / MAX_RETURN for g in chosen] for s in common_seeds(chosen)])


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
        row: dict[str, object] = {
            "variant": v,
            "tasks": scores[v].shape[1],
            "seeds": scores[v].shape[0],
            "diverged": _diverged([r for g in gs for r in g.runs]),  # runs, over all its tasks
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
    name = "p_improvement_over_D"
    row: dict[str, float | None] = dict.fromkeys((name, f"{name}_low", f"{name}_high"))
    if baseline is None or variant == baseline or groups[0].variant in (BASELINE, "O"):
        return row
    tasks = sorted({g.task for g in groups} & {g.task for g in variants[baseline]})
    if not tasks:
        return row
    pair = {"pair": [score_matrix(groups, tasks), score_matrix(variants[baseline], tasks)]}
    points, intervals = _interval_estimates(pair, metrics.probability_of_improvement, reps, seed)
    row[name] = float(np.ravel(points["pair"])[0])
    row[f"{name}_low"], row[f"{name}_high"] = (float(x) for x in np.ravel(intervals["pair"]))
    return row


def probed(groups: Sequence[Group]) -> list[Group]:
    """The groups whose every run has a probe, with the same conditions."""
    return [
        g
        for g in groups
        if all(r.probe for r in g.runs) and len({tuple(r.probe["conditions"]) for r in g.runs}) == 1
    ]


def robustness_rows(groups: Sequence[Group]) -> list[dict[str, object]]:
    """One row per probed group: ``<condition>``, ``_low``, ``_high`` and the same for
    ``sensitivity`` (the relative one) and ``distractor_distance`` (the absolute action change
    it is the numerator of: a policy that barely moves has a small one whatever its ratio)."""
    out = []
    for g in probed(groups):
        row = _key_columns(g, ROBUSTNESS_COLUMNS)
        conditions = [c for c in g.runs[0].probe["conditions"] if c != "own"]
        values = {c: [r.probe["conditions"][c]["mean"] for r in g.runs] for c in conditions}
        values["sensitivity"] = [r.probe["sensitivity"]["relative"] for r in g.runs]
        values["distractor_distance"] = [r.probe["sensitivity"]["distractor"] for r in g.runs]
        for name, v in values.items():
            with_interval(row, name, v)
        out.append(row)
    return out


def write_csv(rows: list[dict[str, object]], path: Path) -> None:
    """``rows`` as a CSV with a header (only the header of :data:`COLUMNS` without rows)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else list(COLUMNS))
        writer.writeheader()
        writer.writerows(rows)


def markdown_table(
    head: Sequence[str],
    rows: Sequence[dict[str, object]],
    columns: Sequence[str],
    metrics: dict[str, int],
    prefix: Sequence[str] = (),
) -> str:
    """A Markdown table ending in a newline: per row the ``prefix`` cells, ``row[c]`` of every
    column, then :func:`cell` of every metric at its number of digits."""
    cells = [
        [*prefix, *(str(r[c]) for c in columns), *(cell(r, m, d) for m, d in metrics.items())] for r in rows
    ]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---"] * len(head)) + " |"]
    return "\n".join([*lines, *("| " + " | ".join(r) + " |" for r in cells)]) + "\n"


def cell(row: dict[str, object], name: str, digits: int) -> str:
    """``mean [low, high]`` of ``row[name]`` (``-`` when it is None)."""
    if row[name] is None:
        return "-"
    return f"{row[name]:.{digits}f} [{row[f'{name}_low']:.{digits}f}, {row[f'{name}_high']:.{digits}f}]"


def markdown(rows: list[dict[str, object]]) -> str:
    """The returns table as Markdown: mean [95 % CI] per metric."""
    head = [*COLUMNS, "final return", "best return", "gate AUROC"]
    return markdown_table(head, rows, COLUMNS, {"final_return": 1, "best_return": 1, "gate_auroc": 3})


def aggregates_markdown(algo: str, rows: list[dict[str, object]]) -> str:
    """The aggregates of one algorithm as Markdown: point estimate [95 % CI] per metric."""
    head = ["algo", "variant", "tasks", "seeds", "diverged runs", "IQM", "median", "mean"]
    head += ["optimality gap", "P(> -D)"]
    names = ("iqm", "median", "mean", "optimality_gap", "p_improvement_over_D")
    return markdown_table(
        head, rows, ("variant", "tasks", "seeds", "diverged"), dict.fromkeys(names, 3), [algo]
    )


def robustness_markdown(table: list[dict[str, object]]) -> str:
    if not table:
        return ""
    names = [k for k in table[0] if k not in ROBUSTNESS_COLUMNS and not k.endswith(("_low", "_high"))]
    digits = {n: 3 if n in ("sensitivity", "distractor_distance") else 1 for n in names}
    return markdown_table([*ROBUSTNESS_COLUMNS, *names], table, ROBUSTNESS_COLUMNS, digits)
