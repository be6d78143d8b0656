"""Build a report: read the runs, draw every figure, write the tables and ``report.md``.

What is compared with what: a figure holds the runs of one algorithm, one *base setting*
(everything but the seed, the task, the mask's and the distractors' keys) and one distractor
family, so the oracle sits with the distractor variants of every family it is the reference of;
within it, a variant run in several settings (e.g. two distractor counts) is drawn once per
setting, labelled ``[k]`` after the numbered settings of ``report.md``. Runs are never averaged
across settings. An algorithm run in several base settings has figures of each, titled by the keys
that set that base setting apart from its others (:func:`base_names`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from absmask_rl.report import figures, statistics
from absmask_rl.report.breakdown import MapError, write_map
from absmask_rl.report.results import Excluded, Group, differences, load
from absmask_rl.report.tuning import TuningError, shown_value
from absmask_rl.report.tuning import write as write_tuning
from absmask_rl.run.jobs import PluginError


class ReportError(ValueError):
    """Nothing to report (no completed run), or a requested figure has no runs."""


@dataclass
class Report:
    out: Path
    groups: list[Group]
    settings: list[str]
    excluded: list[Excluded]
    figures: dict[str, list[Path]] = field(default_factory=dict)  # title -> files


def _write_table(out: Path, name: str, rows: list[dict[str, object]], md: str) -> None:
    """``<name>.csv`` and ``<name>.md`` in ``out``."""
    statistics.write_csv(rows, out / f"{name}.csv")
    (out / f"{name}.md").write_text(md)


def _stem(*parts: str) -> str:
    return "_".join(p.replace("/", "-") for p in parts if p)


def _named(diff: dict[str, str]) -> str:
    """Keys and values as ``report.md``'s list of settings names them: backquoted ``key=value``, commas."""
    return ", ".join(f"`{k}={v}`" for k, v in diff.items())


def base_names(groups: Sequence[Group]) -> dict[str, str]:
    """Per base setting, what sets it apart from its algorithm's other base settings (:func:`_named`;
    empty for an algorithm run in one): the figures of each base setting are titled by it."""
    algo_of = {g.runs[0].base_setting: g.algo for g in groups}  # a base setting has algo.name
    names: dict[str, str] = {}
    for algo in dict.fromkeys(algo_of.values()):
        same = [b for b, a in algo_of.items() if a == algo]
        for b, diff in zip(same, differences(same) if len(same) > 1 else [{}], strict=True):
            names[b] = _named(diff)
    return names


def gate_triple(text: str) -> tuple[str, str, str]:
    """``--gates``' ``algo/task/variant``, checked before any run is read or file written."""
    parts = text.split("/")
    if len(parts) != 3 or not all(parts):
        raise ReportError(f"--gates {text}: expected ALGO/TASK/VARIANT, e.g. sac/cartpole-balance/C")
    return parts[0], parts[1], parts[2]


def _left_out(excluded: Sequence[Excluded], shown: int = 3) -> str:
    """The first ``shown`` excluded runs and why, on one line: without a report, the only place
    that says why there is nothing to report (an unreadable ``summary.json``, a failed run)."""
    if not excluded:
        return ""
    listed = "; ".join(f"{e.path}: {' '.join(e.reason.split())}" for e in excluded[:shown])
    more = f"; {len(excluded) - shown} more" if len(excluded) > shown else ""
    return f" ({len(excluded)} left out: {listed}{more})"


def build(dirs: Sequence[Path], out: Path, gates: Sequence[str] = (), min_evaluations: int = 2) -> Report:
    """Write the report of the runs below ``dirs`` into ``out``. ``gates``: ``algo/task/variant``
    triples that get a Figure-2 style figure of their own (default: the first ``C`` group), checked
    before anything is written (:class:`ReportError`: no half-written ``out``)."""
    out = Path(out)
    triples = [gate_triple(t) for t in gates]
    groups, settings, excluded = load(list(dirs), min_evaluations, skip=out)
    if not groups:
        raise ReportError(
            f"no completed run with >= {min_evaluations} evaluations below {list(map(str, dirs))}"
            + _left_out(excluded)
        )
    if not triples:  # default: the first -C group
        triples = [(g.algo, g.task, g.variant) for g in groups if g.variant == "C"][:1]
    figure2 = [[g for g in groups if (g.algo, g.task, g.variant) == t] for t in triples]
    for (algo, task, variant), matching in zip(triples, figure2, strict=True):
        if not matching:  # before anything is written: no half-written --out
            raise ReportError(f"--gates {algo}/{task}/{variant}: no completed runs of that algo/task/variant")
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out, groups, settings, excluded)

    bases = list(dict.fromkeys(g.runs[0].base_setting for g in groups))
    named = base_names(groups)

    def figure_key(g: Group) -> tuple[str, int]:
        return g.algo, bases.index(g.runs[0].base_setting)

    families: dict[tuple[str, int], set[str]] = {}
    for g in groups:
        families.setdefault(figure_key(g), set()).update({g.family} - {"-"})
    panels: dict[tuple[str, int, str], list[Group]] = {}
    for g in groups:  # one panel per distractor family; the oracle is the reference of each
        for family in [g.family] if g.family != "-" else sorted(families[figure_key(g)]) or ["-"]:
            panels.setdefault((*figure_key(g), family), []).append(g)
    several_families = len({f for (_, _, f) in panels} - {"-"}) > 1
    for (algo, base, family), gs in panels.items():
        suffix = _stem(f"base{base + 1}" if len(bases) > 1 else "", family if several_families else "")
        numbers = ", ".join(f"[{s + 1}]" for s in sorted({g.setting for g in gs}))
        core = algo.upper() + (f", {named[bases[base]]}" if named[bases[base]] else "")
        title = core + (f", {family} distractors" if several_families else "")
        title += f" (settings {numbers})" if figures.several_settings(gs) else ""
        report.figures[f"Figure 1: {title}, mean over tasks"] = figures.figure1(
            algo, gs, out, _stem("figure1", algo, suffix)
        )
        report.figures[f"Appendix A: {title}, per task"] = figures.per_task(
            algo, gs, out, _stem("tasks", algo, suffix)
        )
        for variant in sorted({g.variant for g in gs if g.runs[0].gates}):
            for setting in sorted({g.setting for g in gs if g.variant == variant}):
                vs = [g for g in gs if g.variant == variant and g.setting == setting]
                report.figures[f"Gates over training: {algo.upper()}-{variant} [{setting + 1}], per task"] = (
                    figures.gate_grid(algo, vs, out, _stem("gates", algo, variant, f"s{setting + 1}"))
                )

    for (algo, task, variant), matching in zip(triples, figure2, strict=True):
        for g in matching:
            report.figures[f"Figure 2: gates of {algo.upper()}-{variant} on {task} [{g.setting + 1}]"] = (
                figures.gates(g, out, _stem("figure2", algo, task, variant, f"s{g.setting + 1}"))
            )

    rows = statistics.group_rows(groups)
    _write_table(out, "returns", rows, statistics.markdown(rows))
    aggregate_rows, aggregate_md = [], ""
    for (algo, base, family), all_gs in panels.items():
        # Returns / 1000 compare only DMC tasks: Gymnasium returns have no common maximum.
        gs = [g for g in all_gs if g.backend == "dmc"]
        left_out = sorted({g.task for g in all_gs if g.backend != "dmc"})
        heading = [f"{algo.upper()}, {named[bases[base]]}"] if named[bases[base]] else []
        heading += [f"{family} distractors"] if several_families else []
        if heading:
            aggregate_md += ", ".join(heading) + ":\n\n"
        if left_out:
            aggregate_md += (
                f"{algo.upper()}: {', '.join(left_out)} left out of the aggregates (Gymnasium "
                "returns have no common maximum to normalise by; see returns.md).\n\n"
            )
        if not gs:
            continue
        by_label = figures.by_variant(algo, gs)
        baselines = [label for label, vgs in by_label.items() if vgs[0].variant == statistics.BASELINE]
        rows_algo = statistics.aggregates(by_label, baselines[0] if len(baselines) == 1 else None)
        aggregate_rows += [{"algo": algo, "family": family, **r} for r in rows_algo]
        aggregate_md += statistics.aggregates_markdown(algo, rows_algo) + "\n"  # tables kept apart
    _write_table(out, "aggregates", aggregate_rows, aggregate_md)
    robust = statistics.robustness_rows(groups)
    robust_md = statistics.robustness_markdown(robust)
    if robust:
        _write_table(out, "robustness", robust, robust_md)
        for algo in dict.fromkeys(r["algo"] for r in robust):
            report.figures[f"Robustness: {algo.upper()} under distractor shifts"] = figures.robustness(
                algo, groups, out, _stem("robustness", algo)
            )
    (out / "report.md").write_text(document(report, rows, aggregate_md, robust_md))
    return report


def document(report: Report, rows: list[dict[str, object]], aggregate_md: str, robust_md: str = "") -> str:
    n_runs = sum(len(g.runs) for g in report.groups)
    lines = [
        "# Report",
        "",
        f"{n_runs} runs in {len(report.groups)} groups (algo, task, variant, setting); "
        f"{len(report.excluded)} excluded (listed at the end). Curves: mean over seeds with a 95 % "
        "percentile-bootstrap band over seeds; Figure 1 averages each seed over the tasks first. "
        f"{sum(r.diverged for g in report.groups for r in g.runs)} of the runs diverged: a seed whose "
        "loss or gradient went non-finite was frozen from that frame on and evaluated to the end "
        "of its job with its frozen policy; it enters every curve, table and aggregate with those "
        "returns (never dropped), and the `diverged` columns count such seeds.",
        "",
        "## Settings",
        "",
    ]
    bases = {r.base_setting for g in report.groups for r in g.runs}
    if len(report.settings) == 1:
        lines.append("All runs share one setting ([1]).")
    else:
        if len(bases) == 1:
            lines += [
                "All runs share one base setting; the numbered settings differ only in their variants' "
                "own keys (`mask.*`, `distractors.*`, `aux.*`, `algo.layer_norm`: each variant's "
                "defaults), not in how they were run:",
                "",
            ]
        for i, diff in enumerate(differences(report.settings), start=1):
            lines.append(f"- [{i}] " + _named(diff))
    lines += ["", "## Figures", ""]
    for title, paths in report.figures.items():
        png = next(p for p in paths if p.suffix == ".png")
        lines += [f"### {title}", "", f"![{title}]({png.name}) ([PDF]({png.with_suffix('.pdf').name}))", ""]
    lines += [
        "## Returns and gate AUROC",
        "",
        "Mean over seeds [95 % CI]; final = last evaluation, best = best evaluation; gate AUROC: "
        "probability that a relevant input's final gate exceeds a distractor's. Also as "
        "`returns.csv`.",
        "",
        statistics.markdown(rows),
        "## Aggregates over tasks (rliable)",
        "",
        "Final returns / 1000; point estimate [95 % stratified-bootstrap CI]; a variant's runs are "
        "its seeds present in every one of its tasks. P(> -D): probability of improvement over "
        "the full-input baseline on the tasks both have. Also as `aggregates.csv`.",
        "",
        aggregate_md,
    ]
    if robust_md:
        lines += [
            "## Robustness to distractor shifts (evaluate.py --probe)",
            "",
            "Mean return over seeds [95 % CI] under each distractor condition: `train` the training "
            "env's parameters, `fresh` new in-distribution draws, `shift_x<f>` ranges scaled by f, "
            "`constant` distractors held at their centre; sensitivity: the mean action change when only "
            "the distractor inputs are taken from another state of the seed's evaluation episodes, "
            "relative to the task inputs (0: ignored); distractor_distance: that action change itself. "
            "Also as `robustness.csv`.",
            "",
            robust_md,
        ]
    lines += ["## Excluded runs", ""]
    lines += [f"- `{e.path}`: {e.reason}" for e in report.excluded] or ["None."]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``absmask-report outputs/multirun/<time> [more dirs] [--out DIR]`` (``python report.py`` in a
    checkout). Finds every run below the given directories (single seeds and seed batches), groups
    them by (algo, task, variant, setting) and writes into ``--out`` (default ``<first
    dir>/report``): Figure 1 per algorithm (mean over tasks), the per-task curves of Appendix A, the
    gates over training (Figure 2 for ``--gates algo/task/variant``, a per-task grid per variant),
    ``returns.csv`` / ``returns.md`` and ``report.md``, which links them and lists every excluded
    run and why; with ``--map`` only the breakdown map (:mod:`absmask_rl.report.breakdown`). Exit
    codes: 0 written, 2 nothing to report or a bad argument (one line on stderr)."""
    description = "The paper's figures and tables from the run directories of sweeps."
    parser = argparse.ArgumentParser(prog="absmask-report", description=description)
    parser.add_argument("dirs", nargs="+", type=Path, help="sweep or run directories")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default: DIR/report)")
    parser.add_argument(
        "--gates",
        action="append",
        default=[],
        metavar="ALGO/TASK/VARIANT",
        help="a Figure-2 gate plot of this group (repeatable; default: the first -C group)",
    )
    parser.add_argument("--min-evaluations", type=int, default=2, help="runs with fewer are excluded")
    parser.add_argument(
        "--tuning",
        action="store_true",
        help="also write tuning.md / tuning.csv: each tuned baseline's values and the chosen one",
    )
    parser.add_argument(
        "--map",
        action="store_true",
        help="only the breakdown map (map.md, map.csv, a figure per task): families x ratios x tasks",
    )
    args = parser.parse_args(argv)
    if args.min_evaluations < 1:  # a run with no evaluation has no curve, final or best return
        parser.error(f"--min-evaluations must be >= 1, got {args.min_evaluations}")
    out = args.out or args.dirs[0] / "report"
    try:
        if args.map:
            rows, _, excluded = write_map(args.dirs, out, args.min_evaluations)
        else:
            report = build(args.dirs, out, args.gates, args.min_evaluations)
            tuning = write_tuning(args.dirs, out, args.min_evaluations) if args.tuning else None
    except (ReportError, TuningError, MapError, FileNotFoundError, PluginError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.map:
        missing = sum(r["status"] == "missing" for r in rows)
        print(
            f"{len(rows)} map entries ({missing} missing), {len(excluded)} runs excluded -> {out / 'map.md'}"
        )
        return 0
    n_runs = sum(len(g.runs) for g in report.groups)
    print(
        f"{n_runs} runs, {len(report.groups)} groups, {len(report.excluded)} excluded -> {out / 'report.md'}"
    )
    if tuning is not None:
        chosen = ", ".join(f"{c.method} {c.key}={shown_value(c.value)}" for c in tuning.choices)
        print(f"chosen: {chosen} -> {out / 'tuning.md'}")
    return 0
