"""Study A (§6.1, Appendix B, Fig. 3): gradient dynamics of linear models with a distractor input;
:func:`run` runs the three models and writes the curves, the figure and the summary.

Data ``Y = m X + c`` with ``X ~ N(0, 1)`` and an unrelated distractor ``D ~ U(0, 1)``. Three models:

- ``oracle``: ``w0 + w1 x`` (Proposition 1, Eq. 6-7);
- ``full``: ``w0 + w1 x + w2 d`` (Proposition 2, Eq. 8-9);
- ``gated``: ``w0 + w1 sigma(T phi1) x + w2 sigma(T phi2) d`` with ``phi = 0`` at start
  (Proposition 3, Eq. 10-11), the gates being the foundation's :class:`InputMask`.

Appendix B writes the update as ``w - eta * E[(f - Y) grad f]``, i.e. gradient descent on
``L = 1/2 E[(f - Y)^2]``; both update modes descend that same ``L`` so they share one step size:
``expected`` applies the closed-form expectations of Eq. 7, 9 and 11 (the infinite-data regime; with
temperature ``T`` the ``phi`` updates carry the chain-rule factor ``T``, which is 1 in the paper),
``sampled`` uses autograd on a fresh batch per step. The reported loss is the plain mean squared
error against the true function on a fixed evaluation set per seed.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor

from absmask_rl.modules.mask import InputMask
from absmask_rl.studies import common
from absmask_rl.studies.common import MeanCI

log = logging.getLogger(__name__)

MODELS = ("oracle", "full", "gated")
UPDATE_MODES = ("expected", "sampled")
# Moments of X ~ N(0, 1) and D ~ U(0, 1) (Appendix B.1-B.2); X and D are independent.
E_X, E_X2, E_D, E_D2, E_XD = 0.0, 1.0, 0.5, 1.0 / 3.0, 0.0
INIT_BOUND = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class Problem:
    """``Y = slope * X + intercept``; the released code uses slope 5, intercept -5."""

    slope: float = 5.0
    intercept: float = -5.0


@functools.cache
def _targets(p: Problem, dtype: torch.dtype) -> Tensor:
    """``E[Y z]`` for ``z = (1, X, D)``: ``(c, m, c/2)`` (cached: read-only)."""
    return torch.tensor([p.intercept, p.slope, p.intercept * E_D], dtype=dtype)


def oracle_expected_gradient(w: Tensor, p: Problem) -> Tensor:
    """Eq. 7: ``E[(f - Y) (1, X)] = (w0 - c, w1 - m)`` for ``w`` of shape (..., 2)."""
    return w - _targets(p, w.dtype)[:2]


def full_expected_gradient(w: Tensor, p: Problem) -> Tensor:
    """Eq. 9: ``(w0 + w2/2 - c, w1 - m, w0/2 + w2/3 - c/2)`` for ``w`` of shape (..., 3).

    Written as ``E[z z^T] w - E[Y z]``, one matrix product instead of a dozen small ops: the hot
    loop runs 20,000 steps.
    """
    return w @ exact_second_moments(w.dtype) - _targets(p, w.dtype)


def gated_expected_gradient(
    w: Tensor, alpha: Tensor, temperature: float, p: Problem
) -> tuple[Tensor, Tensor]:
    """Eq. 11 (``T = 1`` there): the expected gradients for ``w`` (..., 3) and ``phi`` (..., 2).

    With ``u = (w0, w1 a1, w2 a2)`` the expected error correlations are
    ``r = E[(f - Y) z] = E[z z^T] u - E[Y z] = (w0 + w2 a2/2 - c, w1 a1 - m, w0/2 + w2 a2/3 - c/2)``;
    then ``grad_w = (r0, a1 r1, a2 r2)`` and ``grad_phi_i = T w_i a_i (1 - a_i) r_i``, since
    ``alpha = sigmoid(T phi)`` has ``d alpha / d phi = T alpha (1 - alpha)``.
    """
    scale = torch.cat([torch.ones_like(alpha[..., :1]), alpha], -1)
    r = (w * scale) @ exact_second_moments(w.dtype) - _targets(p, w.dtype)
    grad_w = r * scale
    grad_phi = temperature * w[..., 1:] * alpha * (1 - alpha) * r[..., 1:]
    return grad_w, grad_phi


def error_coefficients(w: Tensor, alpha: Tensor, p: Problem) -> Tensor:
    """``f - Y = v . (1, X, D)`` with ``v = (w0 - c, w1 a1 - m, w2 a2)``."""
    w0, w1, w2 = w.unbind(-1)
    a1, a2 = alpha.unbind(-1)
    return torch.stack([w0 - p.intercept, w1 * a1 - p.slope, w2 * a2], -1)


def second_moments(x: Tensor, d: Tensor) -> Tensor:
    """``E[z z^T]`` of ``z = (1, X, D)`` over the last axis of ``x, d``; shape (..., 3, 3)."""
    z = torch.stack([torch.ones_like(x), x, d], -1)
    return torch.einsum("...ni,...nj->...ij", z, z) / x.shape[-1]


@functools.cache
def exact_second_moments(dtype: torch.dtype = torch.float64) -> Tensor:
    """The population ``E[z z^T]`` of ``X ~ N(0, 1)`` and ``D ~ U(0, 1)`` (cached: read-only)."""
    return torch.tensor([[1.0, E_X, E_D], [E_X, E_X2, E_XD], [E_D, E_XD, E_D2]], dtype=dtype)


def squared_error(w: Tensor, alpha: Tensor, moments: Tensor, p: Problem) -> Tensor:
    """``E[(f - Y)^2] = v^T E[z z^T] v``: exact for the population or a fixed point set's moments."""
    v = error_coefficients(w, alpha, p)
    return torch.einsum("...i,...ij,...j->...", v, moments.to(v.dtype), v)


def expected_objective(w: Tensor, alpha: Tensor, p: Problem) -> Tensor:
    """``L = 1/2 E[(f - Y)^2]``, the objective whose gradient the closed-form updates are."""
    return 0.5 * squared_error(w, alpha, exact_second_moments(w.dtype), p)


class LinearModels:
    """The three models for ``S`` seeds: weights ``(S, 3)`` each, the gated model's mask.

    The oracle's ``w2`` is 0 and never updated; the oracle and the full model have gates 1. The
    gated model's ``S x 2`` gates are one :class:`InputMask` with a row per seed.
    """

    def __init__(self, initial_w: Tensor, temperature: float) -> None:
        n_seeds = initial_w.shape[0]
        oracle = initial_w.clone()
        oracle[:, 2] = 0.0
        self.w = {"oracle": oracle, "full": initial_w.clone(), "gated": initial_w.clone()}
        self.mask = InputMask(2, temperature, n_seeds=n_seeds).to(initial_w.dtype)
        self.temperature = temperature
        self._ones = torch.ones(n_seeds, 2, dtype=initial_w.dtype)

    def alpha(self, model: str) -> Tensor:
        return self.mask.alpha() if model == "gated" else self._ones

    def expected_step(self, step_size: float, p: Problem) -> None:
        """One step of Eq. 7, 9 and 11 for every seed."""
        with torch.no_grad():
            w = self.w["oracle"]
            w[:, :2] -= step_size * oracle_expected_gradient(w[:, :2], p)
            self.w["full"] -= step_size * full_expected_gradient(self.w["full"], p)
            grad_w, grad_phi = gated_expected_gradient(
                self.w["gated"], self.alpha("gated"), self.temperature, p
            )
            self.w["gated"] -= step_size * grad_w
            self.mask.phi -= step_size * grad_phi

    def sampled_step(self, step_size: float, x: Tensor, d: Tensor, p: Problem) -> None:
        """One autograd step on ``1/2 mean (f - y)^2`` of the batch ``x, d`` (S, N), per seed."""
        y = p.slope * x + p.intercept
        for model in MODELS:
            w = self.w[model].detach().requires_grad_(True)
            self.mask.phi.grad = None
            alpha = self.alpha(model)
            f = w[:, :1] + w[:, 1:2] * alpha[:, :1] * x + w[:, 2:3] * alpha[:, 1:2] * d
            (0.5 * (f - y).pow(2).mean(-1).sum()).backward()
            with torch.no_grad():
                grad = w.grad
                if model == "oracle":
                    grad[:, 2] = 0.0
                self.w[model] = (w - step_size * grad).detach()
                if model == "gated":
                    self.mask.phi -= step_size * self.mask.phi.grad


@dataclass(frozen=True)
class Dynamics:
    """Loss curves ``(steps + 1, S)`` per model, gates ``(steps + 1, S, 2)``, final weights."""

    loss: dict[str, Tensor]
    gates: Tensor
    final_w: dict[str, Tensor]


def initial_weights(seeds: Sequence[int]) -> Tensor:
    """``w ~ U(-1/sqrt 2, 1/sqrt 2)``, shape (S, 3), from each seed's own generator (float64)."""
    return torch.stack(
        [
            (torch.rand(3, generator=g, dtype=torch.float64) * 2 - 1) * INIT_BOUND
            for g in common.generators(seeds, "weights")
        ]
    )


def simulate(
    seeds: Sequence[int],
    update: str,
    steps: int,
    step_size: float,
    temperature: float,
    eval_points: int,
    batch_size: int,
    problem: Problem = Problem(),
) -> Dynamics:
    """Run the three models for every seed; the loss is recorded before each step and at the end."""
    if update not in UPDATE_MODES:
        raise ValueError(f"update must be one of {UPDATE_MODES}, got {update!r}")
    data_gens = common.generators(seeds, "data")

    def draw(n: int) -> tuple[Tensor, Tensor]:
        """``n`` points ``x`` and ``d`` (S, n) per seed, every seed's ``x`` drawn before its ``d``."""
        x = torch.stack([torch.randn(n, generator=g, dtype=torch.float64) for g in data_gens])
        return x, torch.stack([torch.rand(n, generator=g, dtype=torch.float64) for g in data_gens])

    # The fixed evaluation set of each seed enters the loss only through its moments (exact).
    moments = second_moments(*draw(eval_points))
    models = LinearModels(initial_weights(seeds), temperature)
    # Record the parameters at every step, then evaluate all the losses in one batched pass.
    weights = {m: torch.empty(steps + 1, len(seeds), 3, dtype=torch.float64) for m in MODELS}
    gates = torch.empty(steps + 1, len(seeds), 2, dtype=torch.float64)
    for t in range(steps + 1):
        with torch.no_grad():
            for m in MODELS:
                weights[m][t] = models.w[m]
            gates[t] = models.alpha("gated")
        if t == steps:
            break
        if update == "expected":
            models.expected_step(step_size, problem)
        else:
            models.sampled_step(step_size, *draw(batch_size), problem)
    ones = torch.ones_like(gates)
    loss = {m: squared_error(weights[m], gates if m == "gated" else ones, moments, problem) for m in MODELS}
    return Dynamics(loss, gates, {m: w[-1].clone() for m, w in weights.items()})


RULES = {
    "update": common.choice(UPDATE_MODES),
    **dict.fromkeys(("steps", "n_seeds", "batch_size", "eval_points"), common.POSITIVE_INT),
    **dict.fromkeys(("step_size", "temperature"), common.POSITIVE),
    **dict.fromkeys(("slope", "intercept"), common.NUMBER),
}


def validate(cfg: DictConfig) -> None:
    common.check_all(cfg.study, "study", RULES)
    common.check_list("study.thresholds", cfg.study.thresholds, common.POSITIVE)


def _summary(cfg: DictConfig, dyn: Dynamics, curves: dict[str, MeanCI], seconds: float) -> dict[str, Any]:
    s = cfg.study
    reached: dict[str, dict[str, Any]] = {}
    for m in MODELS:
        per_seed = dyn.loss[m].numpy()
        reached[m] = {}
        for threshold in s.thresholds:
            firsts = [common.first_step_at_or_below(curve, threshold) for curve in per_seed.T]
            hit = [f for f in firsts if f is not None]
            reached[m][str(threshold)] = {
                "mean_curve": common.first_step_at_or_below(curves[m].mean, threshold),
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
    curves = {m: common.mean_ci(dyn.loss[m].numpy(), axis=1) for m in MODELS}
    gate_mean = dyn.gates.numpy().mean(1)
    steps = np.arange(s.steps + 1)
    header = ["step"] + [f"{m}_{k}" for m in MODELS for k in ("mean", "ci_low", "ci_high")]
    header += ["gated_gate_x_mean", "gated_gate_d_mean"]
    columns = [steps] + [getattr(curves[m], k) for m in MODELS for k in ("mean", "low", "high")]
    columns += [gate_mean[:, 0], gate_mean[:, 1]]
    rows = zip(*(c.tolist() for c in columns), strict=True)
    common.write_csv(run_dir / "curves.csv", header, list(rows))
    plot_loss_curves(steps, curves, run_dir / "loss.png", f"{s['update']} updates, {s.n_seeds} seeds")
    summary = _summary(cfg, dyn, curves, seconds)
    common.write_summary(run_dir, summary)
    log.info("Study A done in %.1f s: %s", seconds, summary["steps_to_threshold"])
    return summary


def plot_loss_curves(steps: np.ndarray, curves: Mapping[str, MeanCI], path: Path, title: str) -> Path:
    """Fig. 3: mean loss over seeds with its 95 % band, linear and log scale side by side."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, scale in zip(axes, ("linear", "log"), strict=True):
        for name, band in curves.items():
            if scale == "log":
                # A log axis cannot show a band that reaches 0 or below; clip it at the curve's floor.
                floor = np.finfo(np.float64).tiny
                band = MeanCI(np.maximum(band.mean, floor), np.maximum(band.low, floor), band.high)
            common.plot_band(ax, steps, band, name)
        ax.set_yscale(scale)
        ax.set_xlabel("gradient step")
        ax.set_ylabel("MSE to the true function")
        ax.set_title(f"{title} ({scale} scale)")
        ax.grid(alpha=0.3)
    axes[0].legend()
    return common.save_figure(fig, path)
