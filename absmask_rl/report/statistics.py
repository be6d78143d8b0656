"""The statistics of the report: curves on a common frame grid, means over seeds with bootstrap
confidence intervals, the paper's task-averaged curves (§5.1, Figure 1).

Why a bootstrap over seeds: the paper reports the mean over seeds with a 95 % confidence band;
with 5-10 seeds a percentile bootstrap makes no normality assumption. It is hand-written with
numpy (resample seeds with replacement, the 2.5 and 97.5 percentiles of the resampled means) so a
test can recompute it exactly, and seeded so a report is reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from absmask_rl.report.results import Group, Run

CONFIDENCE = 0.95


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


def task_averaged(groups: Sequence[Group], grid: np.ndarray) -> tuple[Band, list[int]]:
    """Figure 1's curve of one variant: each seed's return averaged over the tasks, then the mean
    over seeds with its band. Only seeds present in every task count (returned)."""
    seeds = sorted(set.intersection(*(set(g.seeds) for g in groups)))
    if not seeds:
        raise ValueError("no seed is present in every task")
    per_seed = [
        np.mean([on_grid(next(r for r in g.runs if r.seed == s), grid) for g in groups], axis=0)
        for s in seeds
    ]
    return bootstrap(np.stack(per_seed)), seeds
