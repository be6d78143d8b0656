"""Where the mask breaks: ``absmask-report DIRS --map`` puts distractor families, count ratios and
tasks side by side (``+experiment=breakdown_map`` runs them).

A *cell* is one (algo, task, family, ratio) with a method column per variant: the full-input
baseline ``D`` (``mask=none``) and each masked variant (``C``, ``STG-C``, a plugin's label). The
ratio is the distractor counts, ``<controllable>+<uncontrollable>``, beside the task's relevant
inputs. Per cell and variant, over its seeds (mean and 95 % percentile-bootstrap interval, as the
report's other tables, :func:`~absmask_rl.report.statistics.bootstrap`):

- the final return, and for each masked variant its difference from ``D`` (the two variants'
  seeds resampled independently);
- the gate AUROC and the mean final gate of the relevant, controllable and uncontrollable inputs
  (``summary.json``'s ``alpha_group_mean``; a variant with several masks: its ``critic`` mask,
  else its first), so a family whose distractor gates stay near their start shows even when the
  AUROC is high because the relevant gates rose;
- the policy's input-sensitivity ratios of the controllable and uncontrollable inputs to the
  relevant ones (``summary.json``'s ``input_sensitivity``, else ``evaluate.py --probe``'s;
  :mod:`absmask_rl.evaluation.sensitivity`), for every variant, ``D`` included.

The runs must share one base setting (all keys but the seed, the task, the mask's, the
distractors' and the auxiliary loss's): runs of different budgets or learning rates are refused
in one line naming the keys, never pooled into a cell. The axes are every family, ratio and
variant found for a task; a combination without a completed
run is a *missing* cell, drawn hatched and listed as such in ``map.md`` and ``map.csv``. Files:
``map.csv`` (one row per cell and variant), ``map.md``, and per (algo, task, masked variant) a
figure ``map_<algo>_<task>_<variant>.png``/``.pdf``: family x ratio heat maps of each quantity.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import patheffects

from absmask_rl.report import statistics
from absmask_rl.report.figures import _save
from absmask_rl.report.results import Excluded, Run, differences, load, variant_rank

BASELINE = statistics.BASELINE
GROUPS = ("relevant", "controllable", "uncontrollable")
QUANTITIES = {  # name -> (title, digits); per variant
    "final_return": ("final return", 1),
    "gate_auroc": ("gate AUROC", 3),
    "gate_relevant": ("mean relevant gate", 3),
    "gate_controllable": ("mean controllable gate", 3),
    "gate_uncontrollable": ("mean uncontrollable gate", 3),
    "sensitivity_controllable": ("sensitivity ratio, controllable", 3),
    "sensitivity_uncontrollable": ("sensitivity ratio, uncontrollable", 3),
}


OUTLINE = [patheffects.withStroke(linewidth=2, foreground="white")]  # black text on any colour


class MapError(ValueError):
    """No completed run to draw a map from."""


@dataclass(frozen=True)
class Cell:
    algo: str
    task: str
    family: str
    ratio: str  # "<controllable>+<uncontrollable>"

    @property
    def counts(self) -> tuple[int, int]:
        c, u = self.ratio.split("+")
        return int(c), int(u)


def cell_of(run: Run) -> Cell:
    d = run.summary["distractors"]
    return Cell(run.algo, run.task, d["family"], f"{d['n_controllable']}+{d['n_uncontrollable']}")


def run_values(run: Run) -> dict[str, float | None]:
    """One seed's quantities of :data:`QUANTITIES` (``None``: not measured, e.g. no gates)."""
    s = run.summary
    masks = sorted(s.get("gate_auroc") or {})
    mask = "critic" if "critic" in masks else (masks[0] if masks else None)
    means = (s.get("alpha_group_mean") or {}).get(mask) or {}
    sensitivity = s.get("input_sensitivity") or (run.probe or {}).get("input_sensitivity")
    ratio = (sensitivity or {}).get("policy", {}).get("ratio", {})
    return {
        "final_return": s.get("final_return"),
        "gate_auroc": None if mask is None else s["gate_auroc"][mask],
        **{f"gate_{g}": means.get(g) for g in GROUPS},
        **{f"sensitivity_{g}": ratio.get(g) for g in GROUPS[1:]},
    }


def difference(a: Sequence[float], b: Sequence[float], resamples: int = 2000, seed: int = 0) -> tuple:
    """``(mean(a) - mean(b), low, high)``: the percentile-bootstrap 95 % interval of the difference
    of two independent groups' means, each group's seeds resampled on its own (the map's ``C``
    and ``D`` runs are different experiments; no seed pairs them)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rng = np.random.default_rng(seed)
    diffs = a[rng.integers(0, len(a), (resamples, len(a)))].mean(1)
    diffs = diffs - b[rng.integers(0, len(b), (resamples, len(b)))].mean(1)
    tail = 100 * (1 - statistics.CONFIDENCE) / 2
    low, high = np.percentile(diffs, [tail, 100 - tail])
    return float(a.mean() - b.mean()), float(low), float(high)


def map_rows(runs: Sequence[Run]) -> list[dict[str, object]]:
    """One row per (cell, variant) of every task's full family x ratio x variant grid: its seeds
    and each quantity's mean, low and high; a missing cell has ``seeds`` 0 and no values."""
    by_key: dict[tuple[Cell, str], list[Run]] = {}
    for run in runs:
        by_key.setdefault((cell_of(run), run.variant), []).append(run)
    rows = []
    for algo, task in sorted({(c.algo, c.task) for c, _ in by_key}):
        keys = [(c, v) for c, v in by_key if (c.algo, c.task) == (algo, task)]
        families = sorted({c.family for c, _ in keys})
        ratios = sorted({c.ratio for c, _ in keys}, key=lambda r: Cell("", "", "", r).counts)
        variants = sorted({v for _, v in keys}, key=variant_rank)
        for family in families:
            for ratio in ratios:
                cell = Cell(algo, task, family, ratio)
                for variant in variants:
                    rows.append(
                        _row(cell, variant, by_key.get((cell, variant), []), by_key.get((cell, BASELINE)))
                    )
    return rows


def _row(cell: Cell, variant: str, runs: list[Run], baseline: list[Run] | None) -> dict[str, object]:
    c, u = cell.counts
    row: dict[str, object] = {
        "algo": cell.algo,
        "task": cell.task,
        "family": cell.family,
        "ratio": cell.ratio,
        "n_controllable": c,
        "n_uncontrollable": u,
        "variant": variant,
        "seeds": len(runs),
        "status": "measured" if runs else "missing",
    }
    per_run = [run_values(r) for r in runs]
    for name in QUANTITIES:
        present = [v[name] for v in per_run if v[name] is not None and np.isfinite(v[name])]
        statistics.with_interval(row, name, present)
    diff: tuple = (None, None, None)
    if variant != BASELINE and runs and baseline:
        diff = difference(
            [r.summary["final_return"] for r in runs], [r.summary["final_return"] for r in baseline]
        )
    row |= dict(zip(("return_vs_D", "return_vs_D_low", "return_vs_D_high"), diff, strict=True))
    return row


def _grid(rows: list[dict], variant: str, name: str, families: list[str], ratios: list[str]) -> np.ndarray:
    values = np.full((len(families), len(ratios)), np.nan)
    for r in rows:
        if r["variant"] == variant and r[name] is not None:
            values[families.index(r["family"]), ratios.index(r["ratio"])] = r[name]
    return values


def figure(rows: list[dict], variant: str, out: Path, stem: str) -> list[Path]:
    """One (algo, task)'s map for ``variant`` against ``D``: a family x ratio heat map of each
    quantity, every cell annotated, missing cells hatched."""
    families = list(dict.fromkeys(r["family"] for r in rows))
    ratios = list(dict.fromkeys(r["ratio"] for r in rows))
    panels = [
        (variant, "gate_auroc", "viridis", (0.0, 1.0)),
        (variant, "gate_uncontrollable", "magma", (0.0, 1.0)),
        (variant, "gate_controllable", "magma", (0.0, 1.0)),
        (variant, "sensitivity_uncontrollable", "cividis", None),
        (BASELINE, "sensitivity_uncontrollable", "cividis", None),
        (variant, "sensitivity_controllable", "cividis", None),
        (BASELINE, "sensitivity_controllable", "cividis", None),
        (variant, "return_vs_D", "coolwarm", None),
    ]
    fig, axes = plt.subplots(2, 4, figsize=(4.2 * 4, 0.9 * len(families) * 2 + 2.5), squeeze=False)
    for ax, (who, name, cmap, limits) in zip(axes.flat, panels, strict=True):
        values = _grid(rows, who, name, families, ratios)
        if limits is None:  # a sensitivity's -C and -D panels share one scale; the return is centred
            both = np.concatenate([_grid(rows, v, name, families, ratios) for v in (variant, BASELINE)])
            top = float(np.nanmax(np.abs(both))) if np.isfinite(both).any() else 1.0
            limits = (-top, top) if name == "return_vs_D" else (0.0, top)
        ax.imshow(values, cmap=cmap, aspect="auto", vmin=limits[0], vmax=limits[1])
        for i, family in enumerate(families):
            for j, ratio in enumerate(ratios):
                row = next(
                    (r for r in rows if (r["family"], r["ratio"], r["variant"]) == (family, ratio, who)), None
                )
                missing = row is None or row["status"] == "missing"
                if missing or row[name] is None:
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", color="0.6"))
                    ax.text(j, i, "missing" if missing else "-", ha="center", va="center", fontsize=7)
                    continue
                d = QUANTITIES.get(name, ("", 1))[1]
                text = f"{row[name]:.{d}f}\n[{row[f'{name}_low']:.{d}f}, {row[f'{name}_high']:.{d}f}]"
                ax.text(j, i, text, ha="center", va="center", fontsize=6, path_effects=OUTLINE)
        title = f"return, -{variant} minus -D" if name == "return_vs_D" else f"{QUANTITIES[name][0]} (-{who})"
        ax.set_title(title, fontsize=9)
        ax.set_xticks(range(len(ratios)), ratios, fontsize=8)
        ax.set_yticks(range(len(families)), families, fontsize=8)
        ax.set_xlabel("distractors: controllable + uncontrollable", fontsize=8)
    algo, task = rows[0]["algo"], rows[0]["task"]
    seeds = sorted({r["seeds"] for r in rows if r["variant"] in (variant, BASELINE) and r["seeds"]})
    fig.suptitle(
        f"{algo.upper()}-{variant} vs {algo.upper()}-D on {task} (seeds per cell: {seeds}; mean [95 % CI])"
    )
    fig.tight_layout()
    return _save(fig, out, stem)


def markdown(rows: list[dict]) -> str:
    """Per (algo, task), one table: a row per family and ratio, for each variant its seeds, final
    return, and for the masked ones the return against ``D``, the gate AUROC, the mean gates and
    the sensitivity ratios; ``missing`` where a cell has no run."""
    lines: list[str] = []
    for algo, task in dict.fromkeys((r["algo"], r["task"]) for r in rows):
        rs = [r for r in rows if (r["algo"], r["task"]) == (algo, task)]
        lines += [f"### {algo.upper()} on {task}", ""]
        head = ["family", "ratio", "variant", "seeds", "final return", "return vs -D", "gate AUROC"]
        head += ["gate rel.", "gate ctrl.", "gate unctrl.", "sens. ctrl.", "sens. unctrl."]
        lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        for r in rs:
            if r["status"] == "missing":
                cells = [r["family"], r["ratio"], r["variant"], "0", "missing", *["-"] * (len(head) - 5)]
            else:
                names = ["final_return", "return_vs_D", *list(QUANTITIES)[1:]]  # the return first
                cells = [r["family"], r["ratio"], r["variant"], str(r["seeds"])]
                cells += [statistics.cell(r, n, QUANTITIES.get(n, ("", 1))[1]) for n in names]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_map(
    dirs: Sequence[Path], out: Path, min_evaluations: int = 2
) -> tuple[list[dict], list[Path], list[Excluded]]:
    """``map.csv``, ``map.md`` and the figures of the runs below ``dirs``, into ``out``; returns
    ``(rows, figure files, excluded runs)``."""
    groups, _, excluded = load(list(dirs), min_evaluations, skip=out)
    runs = [r for g in groups for r in g.runs if r.variant != "O"]
    if not runs:
        raise MapError(
            f"no completed run with distractors and >= {min_evaluations} evaluations below "
            f"{list(map(str, dirs))}"
        )
    bases = list(dict.fromkeys(r.base_setting for r in runs))
    if len(bases) > 1:  # as the report's figures: runs of different settings are never averaged
        keys = sorted({k for diff in differences(bases) for k in diff})
        raise MapError(
            f"the runs below {list(map(str, dirs))} were run in {len(bases)} settings (they differ in "
            f"{', '.join(keys)}): give --map the runs of one setting"
        )
    out.mkdir(parents=True, exist_ok=True)
    rows = map_rows(runs)
    statistics.write_csv(rows, out / "map.csv")
    paths: list[Path] = []
    for algo, task in dict.fromkeys((r["algo"], r["task"]) for r in rows):
        rs = [r for r in rows if (r["algo"], r["task"]) == (algo, task)]
        for variant in dict.fromkeys(r["variant"] for r in rs if r["variant"] != BASELINE):
            stem = f"map_{algo}_{task}_{variant}".replace("/", "-")
            paths += figure(rs, variant, out, stem)
    missing = sum(r["status"] == "missing" for r in rows)
    text = [
        "# Where the mask breaks",
        "",
        f"{len(runs)} runs; {len(rows)} (cell, variant) entries, {missing} missing. Mean over seeds "
        "[95 % percentile-bootstrap CI]. Ratio: controllable + uncontrollable distractors. Gates: "
        "mean final gate per input group; sensitivity: the policy's input-sensitivity ratio of that "
        "group to the relevant inputs (per unit of each input's spread). Also as `map.csv`.",
        "",
        *[f"![{p.stem}]({p.name})" for p in paths if p.suffix == ".png"],
        "",
        markdown(rows),
        "## Excluded runs",
        "",
        *([f"- `{e.path}`: {e.reason}" for e in excluded] or ["None."]),
        "",
    ]
    (out / "map.md").write_text("\n".join(text))
    return rows, paths, excluded
