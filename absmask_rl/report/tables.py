"""The report's tables: per (algo, task, variant, setting; its distractor family named), the final
and best evaluation return and the gate AUROC, each as the mean over seeds with its 95 % bootstrap
interval, and how many of its seeds diverged (they are in the means: the returns of their frozen
policies); CSV and Markdown."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from absmask_rl.report.results import Group, Run
from absmask_rl.report.statistics import bootstrap

COLUMNS = ("algo", "task", "variant", "family", "setting", "seeds", "diverged")
METRICS = ("final_return", "best_return", "gate_auroc")


def run_metrics(run: Run) -> dict[str, float | None]:
    """A run's final return (its last evaluation), best return (its best evaluation), and the
    AUROC of its final gates (mean over its masks, e.g. ``separate``'s two; None without a mask)."""
    aurocs = [v for v in run.summary.get("gate_auroc", {}).values() if v is not None]
    return {
        "final_return": float(run.returns[-1]),
        "best_return": float(run.returns.max()),
        "gate_auroc": float(np.mean(aurocs)) if aurocs else None,
    }


def group_rows(groups: Sequence[Group]) -> list[dict[str, object]]:
    """One row per group: mean, low and high of every metric over its seeds."""
    rows = []
    for g in groups:
        diverged = f"{sum(r.diverged for r in g.runs)}/{len(g.runs)}"
        values = (g.algo, g.task, g.variant, g.family, g.setting + 1, len(g.runs), diverged)
        row: dict[str, object] = dict(zip(COLUMNS, values, strict=True))
        per_run = [run_metrics(r) for r in g.runs]
        for metric in METRICS:
            values = [m[metric] for m in per_run if m[metric] is not None]
            band = bootstrap(np.array(values)) if values else None
            for suffix, value in zip(
                ("", "_low", "_high"), (band.mean, band.low, band.high) if band else (None,) * 3, strict=True
            ):
                row[f"{metric}{suffix}"] = None if value is None else float(value)
        rows.append(row)
    return rows


def write_csv(rows: list[dict[str, object]], path: Path) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else list(COLUMNS))
        writer.writeheader()
        writer.writerows(rows)


def _cell(row: dict[str, object], metric: str, digits: int) -> str:
    if row[metric] is None:
        return "-"
    return f"{row[metric]:.{digits}f} [{row[f'{metric}_low']:.{digits}f}, {row[f'{metric}_high']:.{digits}f}]"


def markdown(rows: list[dict[str, object]]) -> str:
    """The table as Markdown: mean [95 % CI] per metric."""
    head = (
        "| algo | task | variant | family | setting | seeds | diverged | final return | best return "
        "| gate AUROC |"
    )
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        cells = [str(r[c]) for c in COLUMNS]
        cells += [_cell(r, "final_return", 1), _cell(r, "best_return", 1), _cell(r, "gate_auroc", 3)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
