"""Validation of study configs before any work starts.

Every error names the full key, the bad value and what is allowed, so a typo on the command line
(``study.update=expectd``) fails in milliseconds instead of after minutes of training.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any


class StudyConfigError(ValueError):
    """A study config value is invalid."""


def check_choice(key: str, value: Any, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise StudyConfigError(f"{key}={value!r} is invalid; allowed values: {list(allowed)}")


def check_choices(key: str, values: Iterable[Any], allowed: Sequence[str]) -> None:
    values = list(values)
    if not values:
        raise StudyConfigError(f"{key} must name at least one of {list(allowed)}, got []")
    for value in values:
        if value not in allowed:
            raise StudyConfigError(f"{key} contains {value!r}; allowed values: {list(allowed)}")
    if len(set(values)) != len(values):
        raise StudyConfigError(f"{key}={values} repeats a value")


def check_positive_int(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise StudyConfigError(f"{key}={value!r} is invalid; allowed values: integers > 0")


def check_non_negative_int(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise StudyConfigError(f"{key}={value!r} is invalid; allowed values: integers >= 0")


def check_positive(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise StudyConfigError(f"{key}={value!r} is invalid; allowed values: numbers > 0")


def check_range(key: str, value: Any, low: float, high: float, closed_high: bool = True) -> None:
    """``low < value <= high`` (or ``< high`` with ``closed_high=False``)."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and low < value
    ok = ok and (value <= high if closed_high else value < high)
    if not ok:
        bracket = "]" if closed_high else ")"
        raise StudyConfigError(
            f"{key}={value!r} is invalid; allowed values: numbers in ({low}, {high}{bracket}"
        )


def check_bool(key: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise StudyConfigError(f"{key}={value!r} is invalid; allowed values: true, false")
