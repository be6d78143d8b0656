"""Study A (§6.1, Fig. 3): run the three linear models, write curves, figure and summary."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from absmask_rl.studies import config_checks as checks
from absmask_rl.studies.linear_regression import MODELS, UPDATE_MODES, Dynamics, Problem, simulate
from absmask_rl.studies.outputs import write_csv, write_summary
from absmask_rl.studies.plots import plot_loss_curves
from absmask_rl.studies.statistics import MeanCI, first_step_at_or_below, mean_ci

log = logging.getLogger(__name__)


def validate(cfg: DictConfig) -> None:
    s = cfg.study
    checks.check_choice("study.update", s["update"], UPDATE_MODES)
    for key in ("steps", "n_seeds", "batch_size", "eval_points"):
        checks.check_positive_int(f"study.{key}", s[key])
    checks.check_positive("study.step_size", s.step_size)
    checks.check_positive("study.temperature", s.temperature)
    for key in ("slope", "intercept"):
        if isinstance(s[key], bool) or not isinstance(s[key], int | float):
            raise checks.StudyConfigError(f"study.{key}={s[key]!r} is invalid; allowed values: numbers")
    if len(s.thresholds) == 0:
        raise checks.StudyConfigError("study.thresholds=[] is invalid; allowed values: a list of numbers > 0")
    for i, threshold in enumerate(s.thresholds):
        checks.check_positive(f"study.thresholds[{i}]", threshold)


def _summary(cfg: DictConfig, dyn: Dynamics, curves: dict[str, MeanCI], seconds: float) -> dict[str, Any]:
    s = cfg.study
    reached: dict[str, dict[str, Any]] = {}
    for m in MODELS:
        per_seed = dyn.loss[m].numpy()
        reached[m] = {}
        for threshold in s.thresholds:
            firsts = [first_step_at_or_below(per_seed[:, k], threshold) for k in range(per_seed.shape[1])]
            hit = [f for f in firsts if f is not None]
            reached[m][str(threshold)] = {
                "mean_curve": first_step_at_or_below(curves[m].mean, threshold),
                "median_over_seeds": float(np.median(hit)) if len(hit) == len(firsts) else None,
                "seeds_reached": len(hit),
            }
    final_gates = dyn.gates[-1].numpy()
    return {
        "study": "linear_regression",
        "seeds": [cfg.seed + k for k in range(s.n_seeds)],
        "update": s["update"],
        "n_seeds": s.n_seeds,
        "steps": s.steps,
        "step_size": s.step_size,
        "temperature": s.temperature,
        "slope": s.slope,
        "intercept": s.intercept,
        "steps_to_threshold": reached,
        "final_loss": {
            m: {"mean": curves[m].mean[-1], "ci95": [curves[m].low[-1], curves[m].high[-1]]} for m in MODELS
        },
        "final_weights": {
            m: {
                "mean": dyn.final_w[m].mean(0).tolist(),
                "std": dyn.final_w[m].std(0).tolist(),
                "names": ["w0", "w1", "w2"],
            }
            for m in MODELS
        },
        "final_gates": {
            "mean": final_gates.mean(0).tolist(),
            "std": final_gates.std(0).tolist(),
            "names": ["x", "d"],
            "seeds_with_d_gate_below_half": int((final_gates[:, 1] < 0.5).sum()),
        },
        "runtime_seconds": seconds,
    }


def run(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    s = cfg.study
    seeds = [cfg.seed + k for k in range(s.n_seeds)]
    log.info("Study A: %s updates, %d seeds x %d steps", s["update"], s.n_seeds, s.steps)
    start = time.perf_counter()
    dyn = simulate(
        seeds,
        s["update"],
        s.steps,
        s.step_size,
        s.temperature,
        s.eval_points,
        s.batch_size,
        Problem(float(s.slope), float(s.intercept)),
    )
    seconds = time.perf_counter() - start
    curves = {m: mean_ci(dyn.loss[m].numpy(), axis=1) for m in MODELS}
    gate_mean = dyn.gates.numpy().mean(1)
    steps = np.arange(s.steps + 1)
    header = ["step"] + [f"{m}_{k}" for m in MODELS for k in ("mean", "ci_low", "ci_high")]
    header += ["gated_gate_x_mean", "gated_gate_d_mean"]
    columns = [steps] + [getattr(curves[m], k) for m in MODELS for k in ("mean", "low", "high")]
    columns += [gate_mean[:, 0], gate_mean[:, 1]]
    rows = zip(*(c.tolist() for c in columns), strict=True)
    write_csv(run_dir / "curves.csv", header, list(rows))
    plot_loss_curves(steps, curves, run_dir / "loss.png", f"{s['update']} updates, {s.n_seeds} seeds")
    summary = _summary(cfg, dyn, curves, seconds)
    write_summary(run_dir, summary)
    log.info("Study A done in %.1f s: %s", seconds, summary["steps_to_threshold"])
    return summary
