"""The report's figures (matplotlib, PNG and PDF): Figure 1 (return vs frames per variant,
averaged over tasks), Appendix A's per-task panels (Figures 5-7) and the gates over training
(Figure 2, Figures 8-10)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from absmask_rl.envs.distractors.transform import label_group
from absmask_rl.report.results import Group, variant_rank
from absmask_rl.report.statistics import Band, bootstrap, common_grid, on_grid, task_averaged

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


def _save(fig: plt.Figure, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, bbox_inches="tight", dpi=150)
    plt.close(fig)
    return paths


def _band(ax: plt.Axes, grid: np.ndarray, band: Band, label: str) -> None:
    (line,) = ax.plot(grid, band.mean, label=label)
    ax.fill_between(grid, band.low, band.high, color=line.get_color(), alpha=0.2, linewidth=0)


def _several_settings(groups: Sequence[Group]) -> bool:
    """Whether some variant appears in more than one setting (its labels then carry ``[k]``)."""
    return len({(g.variant, g.setting) for g in groups}) > len({g.variant for g in groups})


def by_variant(algo: str, groups: Sequence[Group]) -> dict[str, list[Group]]:
    """The groups of one figure by variant label (``SAC-C``, or ``SAC-C [k]`` for a variant in
    several settings), in the paper's variant order, one group per task."""
    several = _several_settings(groups)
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
    cols = min(4, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    several = _several_settings(groups)
    for ax, task in zip(axes.flat, tasks, strict=False):
        for g in sorted(
            (g for g in groups if g.task == task), key=lambda g: (variant_rank(g.variant), g.setting)
        ):
            grid = common_grid(g.runs)
            band = bootstrap(np.stack([on_grid(r, grid) for r in g.runs]))
            _band(ax, grid, band, f"{variant_name(algo, g, several)} ({band.n_seeds})")
        ax.set(title=task, xlabel="frames", ylabel="return")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    fig.tight_layout()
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
    cols = min(4, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, g in zip(axes.flat, tasks, strict=False):
        masks = sorted({m for r in g.runs for m in r.gates})
        _gate_panel(ax, g, "critic" if "critic" in masks else masks[0])
        ax.set_title(f"{g.task} ({len(g.runs)} seeds)")
    axes.flat[0].legend(fontsize=6)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    fig.suptitle(f"{algo.upper()}-{groups[0].variant}: gates over training")
    fig.tight_layout()
    return _save(fig, out, stem)
