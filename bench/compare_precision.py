"""The bf16 learning check: runs that differ only in ``precision``, fp32 against bf16, per task.

    python bench/compare_precision.py DIR [DIR ...]

Reads the completed runs below the directories with ``report.py``'s loader and, for each task,
prints per precision the mean over seeds (95 % bootstrap interval) of the final evaluation
return, of the mean of the last three evaluations, and of the gate AUROC (relevant vs distractor
inputs), then ``P(bf16 > fp32)`` with its 95 % stratified-bootstrap interval (rliable's
probability of improvement on the final returns, as ``report.py``'s aggregates compute it over
-D), per task and over all tasks. Made for the check that decides ``precision=auto`` (docs,
"Seed batches"): walker-walk and cheetah-run, 8 seeds, 50k frames, fp32 vs bf16.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from absmask_rl.report.results import Group, load  # noqa: E402
from absmask_rl.report.statistics import bootstrap, improvement_over, run_metrics  # noqa: E402


def band(values: list[float], digits: int = 1) -> str:
    b = bootstrap(np.array(values))
    return f"{b.mean:.{digits}f} [{b.low:.{digits}f}, {b.high:.{digits}f}]"


def probability(out: dict) -> str:
    low, high = out["p_improvement_over_D_low"], out["p_improvement_over_D_high"]
    return f"{out['p_improvement_over_D']:.2f} [{low:.2f}, {high:.2f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", type=Path)
    args = parser.parse_args()
    groups, _, excluded = load(args.dirs)
    for e in excluded:
        print(f"excluded {e.path}: {e.reason}")
    by_precision: dict[str, list[Group]] = defaultdict(list)
    for g in groups:
        precisions = {OmegaConf.load(r.path / "config.yaml").precision for r in g.runs}
        if len(precisions) != 1:
            raise SystemExit(f"{g.task}: one group mixes precisions {sorted(precisions)}")
        by_precision[precisions.pop()].append(g)
    if set(by_precision) != {"fp32", "bf16"}:
        raise SystemExit(f"need fp32 and bf16 runs, found {sorted(by_precision)}")
    print("| task | precision | seeds | final return | mean of last 3 | gate AUROC | P(bf16 > fp32) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    fp32 = {g.task: g for g in by_precision["fp32"]}
    for g in sorted(by_precision["bf16"], key=lambda g: g.task):
        for name, group in (("fp32", fp32[g.task]), ("bf16", g)):
            metrics = [run_metrics(r) for r in group.runs]
            final = [m["final_return"] for m in metrics]
            last3 = [float(np.mean(r.returns[-3:])) for r in group.runs]
            aurocs = [m["gate_auroc"] for m in metrics if m["gate_auroc"] is not None]
            p = ""
            if name == "bf16":
                p = probability(improvement_over("bf16", [g], "fp32", {"fp32": [fp32[g.task]]}, 2000, 0))
            auroc = band(aurocs, 2) if aurocs else "-"
            cells = [g.task, name, len(group.runs), band(final), band(last3), auroc, p]
            print("| " + " | ".join(map(str, cells)) + " |")
    tasks = sorted(set(fp32) & {g.task for g in by_precision["bf16"]})
    both = improvement_over("bf16", by_precision["bf16"], "fp32", {"fp32": by_precision["fp32"]}, 2000, 0)
    print(f"\nP(bf16 > fp32) over {len(tasks)} tasks: {probability(both)}")


if __name__ == "__main__":
    main()
