"""What both studies share: independent random streams per seed, the config checks, the statistics
over seeds, the run-directory files and the figures' bands.

**Random streams.** Every seed of a study is its own experiment. Its random numbers come from CPU
``torch.Generator``s seeded from ``numpy.random.SeedSequence((seed, stream))``, never from the
global RNG, so running a seed alone or inside a batch of seeds gives the same experiment, and one
stream's draws (say the replay sampling) never shift another's (say the distractor constants).

**Config checks.** Every value is checked before any work starts and every error names the full
key, the bad value and what is allowed, so a typo on the command line (``study.update=expectd``)
fails in milliseconds instead of after minutes of training. A study declares its keys' rules as
one table (``RULES``) that :func:`check_all` applies.

**Statistics.** The band is the Student-t interval of the mean over seeds (the paper's Fig. 3 and
Fig. 4 show a 95 % band over seeds); the mask-vs-full comparison of §6.2 is
``scipy.stats.ttest_rel`` across seeds, one test per state and action.

**Outputs.** The project's run-directory conventions: each run directory holds the resolved config
(``config.yaml``), a ``summary.json`` carrying ``schema_version``, CSV tables and PNG figures.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from omegaconf import DictConfig
from scipy import stats

STREAM_IDS = {
    "weights": 0,  # initial weights (Study A) / network initialisation (Study B)
    "data": 1,  # evaluation points and sampled batches (Study A)
    "distractors": 2,  # W, b, mu of the toy MDP's distractors (Study B)
    "env": 3,  # initial states, exploration, distractor noise, replay sampling (Study B)
    "reference_eval": 4,  # the fresh distractor constants of the reference protocol (Study B)
}
SCHEMA_VERSION = 1


def stream_seed(seed: int, stream: str) -> int:
    """The 64-bit seed of ``stream`` for experiment seed ``seed``."""
    if stream not in STREAM_IDS:
        raise ValueError(f"unknown random stream {stream!r}; known: {sorted(STREAM_IDS)}")
    state = np.random.SeedSequence((int(seed), STREAM_IDS[stream])).generate_state(2, np.uint32)
    return (int(state[0]) | (int(state[1]) << 32)) & 0x7FFF_FFFF_FFFF_FFFF


def generators(seeds: Sequence[int], stream: str) -> list[torch.Generator]:
    """One CPU generator per experiment seed for ``stream``."""
    return [torch.Generator().manual_seed(stream_seed(s, stream)) for s in seeds]


class StudyConfigError(ValueError):
    """A study config value is invalid."""


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_list(v: Any) -> bool:
    """A YAML list (a ``ListConfig`` or a Python sequence), not a string or a scalar."""
    return isinstance(v, Sequence) and not isinstance(v, str)


# A rule: what the error says is allowed, and the test a value passes.
Rule = tuple[str, Callable[[Any], bool]]
POSITIVE_INT: Rule = ("integers > 0", lambda v: _integer(v) and v > 0)
NON_NEGATIVE_INT: Rule = ("integers >= 0", lambda v: _integer(v) and v >= 0)
POSITIVE: Rule = ("numbers > 0", lambda v: _number(v) and v > 0)
NUMBER: Rule = ("numbers", _number)
BOOL: Rule = ("true, false", lambda v: isinstance(v, bool))


def interval(low: float, high: float, closed_high: bool = True) -> Rule:
    """``low < value <= high`` (or ``< high`` with ``closed_high=False``)."""
    bracket = "]" if closed_high else ")"
    return (
        f"numbers in ({low}, {high}{bracket}",
        lambda v: _number(v) and low < v and (v <= high if closed_high else v < high),
    )


def choice(allowed: Sequence[str]) -> Rule:
    return (str(list(allowed)), lambda v: v in allowed)


def check(key: str, value: Any, rule: Rule) -> None:
    allowed, ok = rule
    if not ok(value):
        raise StudyConfigError(f"{key}={value!r} is invalid; allowed values: {allowed}")


def check_list(key: str, values: Sequence[Any], rule: Rule) -> None:
    """A non-empty list whose every item passes ``rule``."""
    if not _is_list(values) or len(values) == 0:
        shown = list(values) if _is_list(values) else values
        raise StudyConfigError(f"{key}={shown!r} is invalid; allowed values: a list of {rule[0]}")
    for i, value in enumerate(values):
        check(f"{key}[{i}]", value, rule)


def check_choices(key: str, values: Sequence[Any], allowed: Sequence[str]) -> None:
    """A non-empty list of distinct values of ``allowed``."""
    if not _is_list(values):  # a bare name is not a one-item list (list("mask") is its letters)
        raise StudyConfigError(f"{key}={values!r} is invalid; allowed values: a list of {list(allowed)}")
    values = list(values)
    if not values:
        raise StudyConfigError(f"{key} must name at least one of {list(allowed)}, got []")
    for value in values:
        if value not in allowed:
            raise StudyConfigError(f"{key} contains {value!r}; allowed values: {list(allowed)}")
    if len(set(values)) != len(values):
        raise StudyConfigError(f"{key}={values} repeats a value")


def check_all(section: DictConfig, prefix: str, rules: Mapping[str, Rule]) -> None:
    """Every ``key: rule`` of ``rules`` applied to ``section[key]``, named ``<prefix>.<key>``."""
    for key, rule in rules.items():
        check(f"{prefix}.{key}", section[key], rule)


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


def _json_safe(value: Any) -> Any:
    """Plain JSON: NaN and infinities become ``null``, numpy scalars become Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_summary(run_dir: Path, summary: Mapping[str, Any]) -> Path:
    path = run_dir / "summary.json"
    payload = {"schema_version": SCHEMA_VERSION, **summary}
    path.write_text(json.dumps(_json_safe(payload), indent=2) + "\n")
    return path


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    """One header line, then ``rows``; floats written with full precision (``repr``)."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow([repr(float(v)) if isinstance(v, float) else v for v in row])
    return path


COLORS = {"oracle": "tab:blue", "full": "tab:green", "gated": "tab:red", "mask": "tab:red"}
LABELS = {"oracle": "oracle", "full": "full (no mask)", "gated": "gated (mask)", "mask": "mask"}


def plot_band(ax: plt.Axes, x: np.ndarray, band: MeanCI, name: str) -> None:
    """One variant's mean over seeds and its band, in the variant's colour."""
    color = COLORS.get(name)
    ax.plot(x, band.mean, color=color, label=LABELS.get(name, name))
    if np.isfinite(band.low).any():
        ax.fill_between(x, band.low, band.high, color=color, alpha=0.25, linewidth=0)


def save_figure(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
