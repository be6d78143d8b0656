"""The report's figures (matplotlib, PNG and PDF): Figure 1 (return vs frames per variant,
averaged over tasks), Appendix A's per-task panels (Figures 5-7), the gates over training
(Figure 2, Figures 8-10) and the returns under distractor shifts (``evaluate.py --probe``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from absmask_rl.envs.distractors.transform import label_group
from absmask_rl.report.results import Group, variant_rank
from absmask_rl.report.statistics import (
    Band,
    common_grid,
    interval,
    on_grid,
    probed,
    task_averaged,
    task_curve,
)

GATE_COLOURS = {
    "relevant": "tab:blue",
    "controllable": "tab:orange",
    "uncontrollable": "tab:red",
    "redundant": "tab:purple",
    "mixed": "tab:gray",
}


def variant_name(algo: str, group: Group, multiple_settings: bool) -> str:
    """``SAC-C``; ``SAC-C [2]`` when one figure holds the variant in several settings."""
    name = f"{algo.upper()}-{group.variant}"
    return f"{name} [{group.setting + 1}]" if multiple_settings else name


def _panels(n: int) -> tuple[plt.Figure, np.ndarray]:
    """A grid of ``n`` panels, four to a row."""
    cols = min(4, n)
    rows = math.ceil(n / cols)
    return plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)


def _tidy(fig: plt.Figure, axes: np.ndarray, used: int) -> None:
    """Hide the panels after the first ``used`` and lay the grid out."""
    for ax in list(axes.flat)[used:]:
        ax.axis("off")
    fig.tight_layout()


def _save(fig: plt.Figure, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, bbox_inches="tight", dpi=150)
    plt.close(fig)
    return paths


def _band(ax: plt.Axes, grid: np.ndarray, band: Band, label: str) -> None:
    (line,) = ax.plot(grid, band.mean, label=label)
    ax.fill_between(grid, band.low, band.high, color=line.get_color(), alpha=0.2, linewidth=0)


def several_settings(groups: Sequence[Group]) -> bool:
    """Whether some variant appears in more than one setting (its labels then carry ``[k]``)."""
    return len({(g.variant, g.setting) for g in groups}) > len({g.variant for g in groups})


def by_variant(algo: str, groups: Sequence[Group]) -> dict[str, list[Group]]:
    """The groups of one figure by variant label (``SAC-C``, or ``SAC-C [k]`` for a variant in
    several settings), in the paper's variant order, one group per task."""
    several = several_settings(groups)
    out: dict[str, list[Group]] = {}
    for g in sorted(groups, key=lambda g: (variant_rank(g.variant), g.setting, g.task)):
        out.setdefault(variant_name(algo, g, several), []).append(g)
    return out


def figure1(algo: str, groups: Sequence[Group], out: Path, stem: str) -> list[Path]:
    """Return vs frames per variant, each seed averaged over the variant's tasks, then mean over
    seeds with its 95 % band (the paper's Figure 1, one algorithm)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, gs in by_variant(algo, groups).items():
        grid = common_grid([r for g in gs for r in g.runs])
        band, seeds = task_averaged(gs, grid)
        _band(ax, grid, band, f"{label} ({len(gs)} tasks, {len(seeds)} seeds)")
    ax.set(xlabel="frames", ylabel="return (mean over tasks)", title=algo.upper())
    ax.legend(fontsize=7)
    return _save(fig, out, stem)


def per_task(algo: str, groups: Sequence[Group], out: Path, stem: str) -> list[Path]:
    """One panel per task, a curve per variant: mean over seeds with its 95 % band (Appendix A)."""
    tasks = sorted({g.task for g in groups})
    fig, axes = _panels(len(tasks))
    several = several_settings(groups)
    for ax, task in zip(axes.flat, tasks, strict=False):
        for g in sorted(
            (g for g in groups if g.task == task), key=lambda g: (variant_rank(g.variant), g.setting)
        ):
            grid = common_grid(g.runs)
            band = task_curve(g, grid)
            _band(ax, grid, band, f"{variant_name(algo, g, several)} ({band.n_seeds})")
        ax.set(title=task, xlabel="frames", ylabel="return")
        ax.legend(fontsize=6)
    _tidy(fig, axes, len(tasks))
    return _save(fig, out, stem)


def _gate_panel(ax: plt.Axes, group: Group, mask: str) -> None:
    runs = [r for r in group.runs if mask in r.gates]
    grid = common_grid(runs)
    gates = np.mean([on_grid(r, grid, r.gates[mask]) for r in runs], axis=0)  # [grid, inputs]
    labels = runs[0].labels
    seen = set()
    for j, label in enumerate(labels):
        kind = label_group(label)
        ax.plot(
            grid,
            gates[:, j],
            color=GATE_COLOURS[kind],
            linewidth=0.8,
            alpha=0.8,
            label=None if kind in seen else kind,
        )
        seen.add(kind)
    ax.set(ylim=(0, 1), xlabel="frames", ylabel=f"gate ({mask})")


def gates(group: Group, out: Path, stem: str) -> list[Path]:
    """Each input's gate over training, mean over seeds; relevant inputs blue, distractors orange
    (controllable) and red (uncontrollable): the paper's Figure 2 for one (algo, task, variant)."""
    masks = sorted({m for r in group.runs for m in r.gates})
    fig, axes = plt.subplots(1, len(masks), figsize=(6 * len(masks), 4), squeeze=False)
    for ax, mask in zip(axes.flat, masks, strict=True):
        _gate_panel(ax, group, mask)
        ax.set_title(f"{group.algo.upper()}-{group.variant} {group.task} ({len(group.runs)} seeds)")
        ax.legend(fontsize=7)
    return _save(fig, out, stem)


def gate_grid(algo: str, groups: Sequence[Group], out: Path, stem: str) -> list[Path]:
    """One panel per task of one (algo, variant): Figures 8-10. A variant with two masks
    (``separate``) shows the critic's."""
    tasks = sorted(groups, key=lambda g: g.task)
    fig, axes = _panels(len(tasks))
    for ax, g in zip(axes.flat, tasks, strict=False):
        masks = sorted({m for r in g.runs for m in r.gates})
        _gate_panel(ax, g, "critic" if "critic" in masks else masks[0])
        ax.set_title(f"{g.task} ({len(g.runs)} seeds)")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle(f"{algo.upper()}-{groups[0].variant}: gates over training")
    _tidy(fig, axes, len(tasks))
    return _save(fig, out, stem)


def robustness(algo: str, groups: Sequence[Group], out: Path, stem: str) -> list[Path]:
    """Left: return vs the distractor ranges' scale factor (1 = in-distribution draws), one line per
    variant, mean over its runs (tasks x seeds) with a 95 % bootstrap band; right: sensitivity."""
    gs = [g for g in probed(groups) if g.algo == algo]
    variants = list(dict.fromkeys(g.variant for g in gs))
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, v in enumerate(variants):
        runs = [r for g in gs if g.variant == v for r in g.runs]
        factors = [1.0, *runs[0].probe["factors"]]
        names = ["fresh", *(f"shift_x{f:g}" for f in factors[1:])]
        bands = [interval([r.probe["conditions"][n]["mean"] for r in runs]) for n in names]
        mean, low, high = (np.array(x) for x in zip(*bands, strict=True))
        (line,) = left.plot(factors, mean, marker="o", label=f"{algo.upper()}-{v}")
        left.fill_between(factors, low, high, alpha=0.2, color=line.get_color())
        s_mean, s_low, s_high = interval([r.probe["sensitivity"]["relative"] for r in runs])
        right.bar(i, s_mean, yerr=[[s_mean - s_low], [s_high - s_mean]], color=line.get_color(), capsize=3)
    left.set_xscale("log")
    ticks = [1.0, *gs[0].runs[0].probe["factors"]]
    left.set_xticks(ticks, [f"{f:g}" for f in ticks])
    left.minorticks_off()
    left.set(xlabel="distractor ranges x factor (1: in distribution)", ylabel="return")
    left.legend(fontsize=8)
    right.set_xticks(range(len(variants)), [f"{algo.upper()}-{v}" for v in variants])
    right.set_ylabel("sensitivity to distractors")
    fig.tight_layout()
    return _save(fig, out, stem)
