"""Study B (§6.2, Fig. 4, 11, 12): DQN policy evaluation in the toy MDP with and without a mask.

For each variant (``oracle``: input ``s``; ``full``: ``s`` plus the distractors; ``mask``: the same
input through the mask) and each seed, a DQN is trained and its ``Q(s, a)`` on the 20 grid states is
compared to value iteration's ``Q*``. Statistics: per state and action the mean squared error over
seeds with a 95 % band, and a paired t-test of mask against full across seeds.

Default protocol (consistent): one ``gamma`` for the DQN and the ground truth, the time limit a
truncation, and evaluation inputs built from each seed's own training constants (``x_con = b``,
the value at ``a = 0``; ``x_unc = mu``, the mean). ``reference_protocol=true`` reproduces the
released code instead: DQN ``gamma = reference_gamma`` (0.99) against a ``gamma`` ground truth,
the time limit as a terminal state, and evaluation constants ``b, mu`` drawn afresh.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from absmask_rl.studies import config_checks as checks
from absmask_rl.studies.batched_qnet import SeedBatchedQNet
from absmask_rl.studies.dqn import DQNSettings, evaluation_q, train_dqn
from absmask_rl.studies.outputs import write_csv, write_summary
from absmask_rl.studies.plots import plot_q_errors
from absmask_rl.studies.seeds import generators
from absmask_rl.studies.statistics import PairedTest, mean_ci, paired_test
from absmask_rl.studies.toy_distractors import SeedDistractors
from absmask_rl.studies.toy_mdp import N_ACTIONS, RandMDP, discretise, value_iteration

log = logging.getLogger(__name__)

VARIANTS = ("oracle", "full", "mask")


def validate(cfg: DictConfig) -> None:
    s = cfg.study
    checks.check_choices("study.variants", s.variants, VARIANTS)
    for key in (
        "n_states",
        "n_seeds",
        "episodes",
        "episode_length",
        "batch_size",
        "buffer_size",
        "target_update_episodes",
    ):
        checks.check_positive_int(f"study.{key}", s[key])
    if s.n_states < 2:
        raise checks.StudyConfigError(
            f"study.n_states={s.n_states!r} is invalid; allowed values: integers >= 2"
        )
    for key in ("mdp_seed", "n_controllable", "n_uncontrollable"):
        checks.check_non_negative_int(f"study.{key}", s[key])
    if len(s.hidden) == 0:
        raise checks.StudyConfigError("study.hidden=[] is invalid; allowed values: a list of integers > 0")
    for i, width in enumerate(s.hidden):
        checks.check_positive_int(f"study.hidden[{i}]", width)
    checks.check_positive("study.temperature", s.temperature)
    checks.check_positive("study.lr", s.lr)
    checks.check_positive("study.vi_tolerance", s.vi_tolerance)
    checks.check_range("study.gamma", s.gamma, 0.0, 1.0, closed_high=False)
    checks.check_range("study.reference_gamma", s.reference_gamma, 0.0, 1.0, closed_high=False)
    checks.check_range("study.eps_start", s.eps_start, 0.0, 1.0)
    checks.check_range("study.eps_end", s.eps_end, -1e-12, 1.0)
    checks.check_range("study.eps_decay", s.eps_decay, 0.0, 1.0)
    checks.check_range("study.significance", s.significance, 0.0, 1.0, closed_high=False)
    checks.check_bool("study.reference_protocol", s.reference_protocol)


def evaluation_distractors(training: SeedDistractors, seeds: list[int], reference: bool) -> torch.Tensor:
    """The fixed distractor inputs (S, n_con + n_unc) appended to every evaluation state.

    Default: the seed's own training constants, ``x_con = b`` (``a = 0``) and ``x_unc = mu``.
    Reference protocol: the same construction from constants drawn afresh, as the released code does.
    """
    if reference:
        fresh = SeedDistractors.sample(
            seeds, training.n_controllable, training.n_uncontrollable, "reference_eval"
        )
        return fresh.at_evaluation()
    return training.at_evaluation()


def _input_labels(n_con: int, n_unc: int) -> list[str]:
    return (
        ["state"]
        + [f"controllable[{i}]" for i in range(n_con)]
        + [f"uncontrollable[{i}]" for i in range(n_unc)]
    )


def _comparison_summary(test: PairedTest) -> dict[str, Any]:
    per_action = {
        str(a): {"mask_better": int(test.a_lower[:, a].sum()), "mask_worse": int(test.a_higher[:, a].sum())}
        for a in range(N_ACTIONS)
    }
    return {
        "mask_better": int(test.a_lower.sum()),
        "mask_worse": int(test.a_higher.sum()),
        "not_significant": int((~test.significant).sum()),
        "cells": int(test.significant.size),
        "per_action": per_action,
    }


def run(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    s = cfg.study
    seeds = [cfg.seed + k for k in range(s.n_seeds)]
    mdp = RandMDP.generate(s.mdp_seed)
    grid = discretise(mdp, s.n_states)
    q_true, vi_iterations = value_iteration(grid, s.gamma, s.vi_tolerance)
    reference = bool(s.reference_protocol)
    settings = DQNSettings(
        episodes=s.episodes,
        episode_length=s.episode_length,
        gamma=s.reference_gamma if reference else s.gamma,
        hidden=tuple(s.hidden),
        lr=s.lr,
        batch_size=s.batch_size,
        buffer_size=s.buffer_size,
        eps_start=s.eps_start,
        eps_decay=s.eps_decay,
        eps_end=s.eps_end,
        target_update_episodes=s.target_update_episodes,
        time_limit_terminal=reference,
    )
    n_con, n_unc = s.n_controllable, s.n_uncontrollable
    distractors = SeedDistractors.sample(seeds, n_con, n_unc)
    evaluation_inputs = evaluation_distractors(distractors, seeds, reference)
    states = torch.as_tensor(grid.states)
    errors: dict[str, np.ndarray] = {}
    q_values: dict[str, np.ndarray] = {}
    training: dict[str, dict[str, np.ndarray]] = {}
    runtime: dict[str, float] = {}
    gates = None
    for variant in s.variants:
        with_distractors = variant != "oracle"
        qnet = SeedBatchedQNet(
            1 + (n_con + n_unc) * with_distractors,
            N_ACTIONS,
            settings.hidden,
            generators(seeds, "weights"),
            mask=variant == "mask",
            temperature=s.temperature,
        )
        log.info("Study B: training %s (%d seeds x %d episodes)", variant, len(seeds), s.episodes)
        start = time.perf_counter()
        diagnostics = train_dqn(
            qnet, mdp, seeds, settings, distractors if with_distractors else None, (n_con, n_unc)
        )
        runtime[variant] = time.perf_counter() - start
        log.info("Study B: %s trained in %.1f s", variant, runtime[variant])
        q = evaluation_q(qnet, states, evaluation_inputs if with_distractors else None)
        q_values[variant] = q.double().numpy()
        errors[variant] = (q_values[variant] - q_true[None]) ** 2
        training[variant] = {k: v.numpy() for k, v in diagnostics.items()}
        if variant == "mask":
            gates = qnet.alpha().detach().double().numpy()
    test = None
    if "mask" in errors and "full" in errors:
        test = paired_test(errors["mask"], errors["full"], alpha=s.significance)
    bands = {v: mean_ci(e, axis=0) for v, e in errors.items()}
    _write_tables(run_dir, grid, q_true, seeds, q_values, errors, bands, test, training, gates, n_con, n_unc)
    title = f"T = {s.temperature:g}, {len(seeds)} seeds, {s.episodes} episodes" + (
        ", reference protocol" if reference else ""
    )
    plot_q_errors(
        grid.states, bands, None if test is None else test.significant, run_dir / "q_error.png", title
    )
    summary = {
        "study": "toy_mdp",
        "seeds": seeds,
        "temperature": s.temperature,
        "reference_protocol": reference,
        "gamma_ground_truth": s.gamma,
        "gamma_dqn": settings.gamma,
        "time_limit": "terminal" if reference else "truncation",
        "evaluation_distractors": "fresh constants" if reference else "training constants (b, mu)",
        "mdp_seed": s.mdp_seed,
        "n_seeds": len(seeds),
        "episodes": s.episodes,
        "value_iteration_iterations": vi_iterations,
        "significance": s.significance,
        "mean_squared_error": {
            v: dict(zip(("mean", "ci95_low", "ci95_high"), _seed_average(e), strict=True))
            for v, e in errors.items()
        },
        "mask_vs_full": None if test is None else _comparison_summary(test),
        "final_gates": None if gates is None else _gate_summary(gates, n_con, n_unc),
        "runtime_seconds": {**runtime, "total": sum(runtime.values())},
    }
    write_summary(run_dir, summary)
    log.info("Study B done: %s", {k: summary[k] for k in ("mean_squared_error", "mask_vs_full")})
    return summary


def _seed_average(err: np.ndarray) -> tuple[float, float, float]:
    """Mean over states and actions per seed, then mean and 95 % band over seeds."""
    band = mean_ci(err.reshape(err.shape[0], -1).mean(-1), axis=0)
    return float(band.mean), float(band.low), float(band.high)


def _gate_summary(gates: np.ndarray, n_con: int, n_unc: int) -> dict[str, Any]:
    groups = {
        "state": gates[:, :1],
        "controllable": gates[:, 1 : 1 + n_con],
        "uncontrollable": gates[:, 1 + n_con :],
    }
    return {name: float(g.mean()) if g.size else None for name, g in groups.items()}


def _write_tables(
    run_dir: Path,
    grid: Any,
    q_true: np.ndarray,
    seeds: list[int],
    q_values: dict[str, np.ndarray],
    errors: dict[str, np.ndarray],
    bands: dict[str, Any],
    test: PairedTest | None,
    training: dict[str, dict[str, np.ndarray]],
    gates: np.ndarray | None,
    n_con: int,
    n_unc: int,
) -> None:
    variants = list(errors)
    n_states = grid.states.size
    write_csv(
        run_dir / "ground_truth.csv",
        ["state_index", "state", "action", "next_state_index", "q_true"],
        [
            [i, float(grid.states[i]), a, int(grid.next_index[i, a]), float(q_true[i, a])]
            for i in range(n_states)
            for a in range(N_ACTIONS)
        ],
    )
    header = ["state_index", "state", "action", "q_true"]
    header += [f"{v}_{k}" for v in variants for k in ("mse_mean", "mse_ci_low", "mse_ci_high")]
    header += ["mask_minus_full", "t_statistic", "p_value", "significant", "direction"]
    rows = []
    for i in range(n_states):
        for a in range(N_ACTIONS):
            row: list[Any] = [i, float(grid.states[i]), a, float(q_true[i, a])]
            for v in variants:
                row += [float(bands[v].mean[i, a]), float(bands[v].low[i, a]), float(bands[v].high[i, a])]
            if test is None:
                row += ["", "", "", "", ""]
            else:
                direction = "better" if test.a_lower[i, a] else "worse" if test.a_higher[i, a] else ""
                row += [
                    float(test.mean_difference[i, a]),
                    float(test.statistic[i, a]),
                    float(test.p_value[i, a]),
                    bool(test.significant[i, a]),
                    direction,
                ]
            rows.append(row)
    write_csv(run_dir / "q_errors.csv", header, rows)
    write_csv(
        run_dir / "q_errors_per_seed.csv",
        ["variant", "seed", "state_index", "state", "action", "q", "q_true", "squared_error"],
        [
            [
                v,
                seed,
                i,
                float(grid.states[i]),
                a,
                float(q_values[v][k, i, a]),
                float(q_true[i, a]),
                float(errors[v][k, i, a]),
            ]
            for v in variants
            for k, seed in enumerate(seeds)
            for i in range(n_states)
            for a in range(N_ACTIONS)
        ],
    )
    train_rows = []
    for v in variants:
        ret, loss = training[v]["return"], training[v]["td_loss"]
        for e in range(ret.shape[0]):
            train_rows.append(
                [
                    v,
                    e,
                    float(ret[e].mean()),
                    float(np.nanmean(loss[e])) if np.isfinite(loss[e]).any() else float("nan"),
                ]
            )
    write_csv(run_dir / "training.csv", ["variant", "episode", "return_mean", "td_loss_mean"], train_rows)
    if gates is not None:
        labels = _input_labels(n_con, n_unc)
        write_csv(
            run_dir / "gates.csv",
            ["seed", "input", "gate"],
            [
                [seed, labels[j], float(gates[k, j])]
                for k, seed in enumerate(seeds)
                for j in range(len(labels))
            ],
        )
