"""The paper's figures and tables from the run directories of sweeps:
``python report.py outputs/multirun/<time> [more dirs] [--out DIR]``.

Finds every run below the given directories (single seeds and seed batches), groups them by
(algo, task, variant, setting) and writes into ``--out`` (default ``<first dir>/report``):
Figure 1 per algorithm (mean over tasks), the per-task curves of Appendix A, the gates over
training (Figure 2 for ``--gates algo/task/variant``, a per-task grid per variant), ``returns.csv``
/ ``returns.md`` and ``report.md``, which links them and lists every excluded run and why.
Exit codes: 0 written, 2 nothing to report or a bad argument (one line on stderr).
"""

import matplotlib

matplotlib.use("Agg")  # files only, never a window

import argparse
import sys
from pathlib import Path

from absmask_rl.report.build import ReportError, build
from absmask_rl.report.tuning import TuningError, shown_value
from absmask_rl.report.tuning import write as write_tuning
from absmask_rl.run.jobs import PluginError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    args = parser.parse_args()
    out = args.out or args.dirs[0] / "report"
    try:
        report = build(args.dirs, out, args.gates, args.min_evaluations)
        tuning = write_tuning(args.dirs, out, args.min_evaluations) if args.tuning else None
    except (ReportError, TuningError, FileNotFoundError, PluginError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    n_runs = sum(len(g.runs) for g in report.groups)
    print(
        f"{n_runs} runs, {len(report.groups)} groups, {len(report.excluded)} excluded -> {out / 'report.md'}"
    )
    if tuning is not None:
        chosen = ", ".join(f"{c.method} {c.key}={shown_value(c.value)}" for c in tuning.choices)
        print(f"chosen: {chosen} -> {out / 'tuning.md'}")


if __name__ == "__main__":
    main()
