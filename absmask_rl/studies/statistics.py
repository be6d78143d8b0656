"""Statistics over seeds for both studies: 95 % confidence bands, paired t-tests, crossings.

The band is the Student-t interval of the mean over seeds (the paper's Fig. 3 and Fig. 4 show a
95 % band over seeds); the mask-vs-full comparison of §6.2 is ``scipy.stats.ttest_rel`` across
seeds, one test per state and action.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class MeanCI:
    """Mean over seeds and the bounds of its two-sided confidence interval."""

    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def mean_ci(samples: np.ndarray, axis: int = 0, level: float = 0.95) -> MeanCI:
    """Student-t interval of the mean along ``axis`` (NaN bounds with fewer than two seeds)."""
    samples = np.asarray(samples, dtype=np.float64)
    n = samples.shape[axis]
    mean = samples.mean(axis=axis)
    if n < 2:
        nan = np.full_like(mean, np.nan)
        return MeanCI(mean, nan, nan)
    sem = samples.std(axis=axis, ddof=1) / np.sqrt(n)
    half = stats.t.ppf(0.5 + level / 2, df=n - 1) * sem
    return MeanCI(mean, mean - half, mean + half)


@dataclass(frozen=True)
class PairedTest:
    """``ttest_rel(a, b)`` per cell: ``t < 0`` means ``a`` is lower than ``b`` on average."""

    mean_difference: np.ndarray  # mean over seeds of a - b
    statistic: np.ndarray
    p_value: np.ndarray
    significant: np.ndarray  # p < alpha (False where the test is undefined)
    a_lower: np.ndarray  # significant and a < b
    a_higher: np.ndarray  # significant and a > b


def paired_test(a: np.ndarray, b: np.ndarray, alpha: float = 0.05, axis: int = 0) -> PairedTest:
    """Paired t-test of ``a`` against ``b`` across seeds (``axis``), one per remaining cell."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need the same shape, got {a.shape} and {b.shape}")
    diff = (a - b).mean(axis=axis)
    with np.errstate(divide="ignore", invalid="ignore"):
        result = stats.ttest_rel(a, b, axis=axis)
    p = np.asarray(result.pvalue, dtype=np.float64)
    significant = np.nan_to_num(p, nan=1.0) < alpha
    return PairedTest(
        mean_difference=diff,
        statistic=np.asarray(result.statistic, dtype=np.float64),
        p_value=p,
        significant=significant,
        a_lower=significant & (diff < 0),
        a_higher=significant & (diff > 0),
    )


def first_step_at_or_below(curve: np.ndarray, threshold: float) -> int | None:
    """The first index where ``curve <= threshold`` (``None`` if never)."""
    hits = np.flatnonzero(np.asarray(curve) <= threshold)
    return int(hits[0]) if hits.size else None
