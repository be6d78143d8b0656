"""Where a group-lasso job's relevance ranking comes from: ``python scripts/group_lasso_scores.py DIR``.

The weighted score of input ``j`` is ``sd_j ||W[:, j]||`` (``mask.scale=std``, docs "Baselines").
It ranks the inputs well when the learned column norms carry the ranking, and as the inputs'
scales do when they don't: the networks start with the same column norms whatever an input's
scale, so early in training the score is the scale. For each seed of each group-lasso job at or
below ``DIR``, this prints the AUROC (task inputs above distractors) of three scores: the inputs'
standard deviations alone, the first layers' column norms alone, and their product (the score
recorded in ``summary.json``), per network. Under ``mask.scale=standardised`` the networks read
standardised inputs, so the score is the column norm itself and the sd is the one measured on the
first update's batch. It reads the latest checkpoint and rebuilds the agent with ``evaluate.py``'s
loader; it steps no env.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from absmask_rl.report.saved_runs import SavedRunError, find_jobs, load_agent, load_job
from absmask_rl.run.checkpoint import CheckpointError
from absmask_rl.run.records import gate_auroc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dirs", nargs="+", type=Path, help="job or sweep directories")
    args = parser.parse_args(argv)
    try:
        jobs = [load_job(d) for d in find_jobs(args.dirs)]
    except (SavedRunError, CheckpointError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    jobs = [j for j in jobs if j.cfg.mask.mode == "group_lasso"]
    if not jobs:
        where = " ".join(map(str, args.dirs))
        print(f"error: no group-lasso job (mask=group_lasso) under {where}", file=sys.stderr)
        return 2
    print("job  seed  AUROC of: sd | actor norm, score | critic norm, score")
    for job in jobs:
        loaded = load_agent(job, episodes=1)
        try:
            method = loaded.method
            standardised = method.inputs is not None
            if method.scale is None and not standardised:
                print(f"{job.job_dir}: mask.scale=none, its scores are the column norms")
                continue
            gates, _ = method.scores()
            scores = {net: gates[net] for net in ("actor", "critic")}
            for k in range(len(loaded.seeds)):
                sd = method.inputs.sd[k] if standardised else method.scale[k]
                cells = [f"{gate_auroc(sd, loaded.labels):.3f}"]
                for score in scores.values():
                    # the unweighted column norm (up to a factor); standardised: the score itself
                    norm = score[k] if standardised else score[k] / sd.clamp_min(1e-12)
                    both = (gate_auroc(norm, loaded.labels), gate_auroc(score[k], loaded.labels))
                    cells.append(f"{both[0]:.3f}, {both[1]:.3f}")
                print(f"{job.job_dir}  {job.cfg.seed + k}  " + " | ".join(cells))
        finally:
            loaded.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
