"""The report's robustness table and figure, from ``evaluate.py --probe`` (``evaluate/
evaluation.json`` in a run directory): per (algo, task, variant, setting) the mean return under
each distractor condition and the policy's sensitivity to the distractors, mean over seeds with a
95 % bootstrap interval (:mod:`absmask_rl.analysis.probe` defines the conditions)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from absmask_rl.report.results import Group
from absmask_rl.report.statistics import bootstrap

COLUMNS = ("algo", "task", "variant", "family", "setting", "seeds")


def probed(groups: Sequence[Group]) -> list[Group]:
    """The groups whose every run has a probe, with the same conditions."""
    out = []
    for g in groups:
        probes = [r.probe for r in g.runs]
        if all(probes) and len({tuple(p["conditions"]) for p in probes}) == 1:
            out.append(g)
    return out


def conditions(group: Group) -> list[str]:
    return [c for c in group.runs[0].probe["conditions"] if c != "own"]


def _interval(values: Sequence[float]) -> tuple[float, float, float]:
    band = bootstrap(np.array(values, dtype=float))
    return float(band.mean), float(band.low), float(band.high)


def rows(groups: Sequence[Group]) -> list[dict[str, object]]:
    """One row per probed group: ``<condition>``, ``_low``, ``_high`` and the same for
    ``sensitivity`` (the relative one) and ``distractor_distance`` (the absolute action change
    it is the numerator of: a policy that barely moves has a small one whatever its ratio)."""
    out = []
    for g in probed(groups):
        row: dict[str, object] = dict(
            zip(COLUMNS, (g.algo, g.task, g.variant, g.family, g.setting + 1, len(g.runs)), strict=True)
        )
        metrics = {c: [r.probe["conditions"][c]["mean"] for r in g.runs] for c in conditions(g)}
        metrics["sensitivity"] = [r.probe["sensitivity"]["relative"] for r in g.runs]
        metrics["distractor_distance"] = [r.probe["sensitivity"]["distractor"] for r in g.runs]
        for name, values in metrics.items():
            row[name], row[f"{name}_low"], row[f"{name}_high"] = _interval(values)
        out.append(row)
    return out


def _cell(row: dict[str, object], name: str) -> str:
    d = 3 if name in ("sensitivity", "distractor_distance") else 1
    return f"{row[name]:.{d}f} [{row[f'{name}_low']:.{d}f}, {row[f'{name}_high']:.{d}f}]"


def markdown(table: list[dict[str, object]]) -> str:
    if not table:
        return ""
    names = [k for k in table[0] if k not in COLUMNS and not k.endswith(("_low", "_high"))]
    head = [*COLUMNS, *names]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---"] * len(head)) + " |"]
    for r in table:
        cells = [str(r[c]) for c in COLUMNS] + [_cell(r, n) for n in names]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(algo: str, groups: Sequence[Group], out: Path, stem: str) -> list[Path]:
    """Left: return vs the distractor ranges' scale factor (1 = in-distribution draws), one line per
    variant, mean over its runs (tasks x seeds) with a 95 % bootstrap band; right: sensitivity."""
    gs = [g for g in probed(groups) if g.algo == algo]
    variants = list(dict.fromkeys(g.variant for g in gs))
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, v in enumerate(variants):
        runs = [r for g in gs if g.variant == v for r in g.runs]
        factors = [1.0, *runs[0].probe["factors"]]
        names = ["fresh", *(f"shift_x{f:g}" for f in factors[1:])]
        bands = [_interval([r.probe["conditions"][n]["mean"] for r in runs]) for n in names]
        mean, low, high = (np.array(x) for x in zip(*bands, strict=True))
        (line,) = left.plot(factors, mean, marker="o", label=f"{algo.upper()}-{v}")
        left.fill_between(factors, low, high, alpha=0.2, color=line.get_color())
        s_mean, s_low, s_high = _interval([r.probe["sensitivity"]["relative"] for r in runs])
        right.bar(i, s_mean, yerr=[[s_mean - s_low], [s_high - s_mean]], color=line.get_color(), capsize=3)
    left.set_xscale("log")
    ticks = [1.0, *gs[0].runs[0].probe["factors"]]
    left.set_xticks(ticks, [f"{f:g}" for f in ticks])
    left.minorticks_off()
    left.set_xlabel("distractor ranges x factor (1: in distribution)")
    left.set_ylabel("return")
    left.legend(fontsize=8)
    right.set_xticks(range(len(variants)), [f"{algo.upper()}-{v}" for v in variants])
    right.set_ylabel("sensitivity to distractors")
    fig.tight_layout()
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, bbox_inches="tight", dpi=150)
    plt.close(fig)
    return paths
