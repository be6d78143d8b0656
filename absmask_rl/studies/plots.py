"""Figures of the studies: Fig. 3 (linear-model loss curves) and Fig. 4, 11, 12 (toy-MDP Q errors)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from absmask_rl.studies.statistics import MeanCI

COLORS = {"oracle": "tab:blue", "full": "tab:green", "gated": "tab:red", "mask": "tab:red"}
LABELS = {"oracle": "oracle", "full": "full (no mask)", "gated": "gated (mask)", "mask": "mask"}


def _band(ax: plt.Axes, x: np.ndarray, band: MeanCI, name: str) -> None:
    color = COLORS.get(name)
    ax.plot(x, band.mean, color=color, label=LABELS.get(name, name))
    if np.isfinite(band.low).any():
        ax.fill_between(x, band.low, band.high, color=color, alpha=0.25, linewidth=0)


def plot_loss_curves(steps: np.ndarray, curves: Mapping[str, MeanCI], path: Path, title: str) -> Path:
    """Fig. 3: mean loss over seeds with its 95 % band, linear and log scale side by side."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, scale in zip(axes, ("linear", "log"), strict=True):
        for name, band in curves.items():
            if scale == "log":
                # A log axis cannot show a band that reaches 0 or below; clip it at the curve's floor.
                floor = np.finfo(np.float64).tiny
                band = MeanCI(np.maximum(band.mean, floor), np.maximum(band.low, floor), band.high)
            _band(ax, steps, band, name)
        ax.set_yscale(scale)
        ax.set_xlabel("gradient step")
        ax.set_ylabel("MSE to the true function")
        ax.set_title(f"{title} ({scale} scale)")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_q_errors(
    states: np.ndarray,
    errors: Mapping[str, MeanCI],
    significant: np.ndarray | None,
    path: Path,
    title: str,
) -> Path:
    """Fig. 4: per-state squared Q error, one panel per action; stars where mask vs full differ.

    ``errors[variant]`` holds arrays of shape (n_states, 2); ``significant`` is (n_states, 2).
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for action, ax in enumerate(axes):
        for name, band in errors.items():
            _band(ax, states, MeanCI(band.mean[:, action], band.low[:, action], band.high[:, action]), name)
        if significant is not None and significant[:, action].any():
            marked = states[significant[:, action]]
            ax.scatter(
                marked,
                np.zeros_like(marked),
                marker="*",
                color="black",
                s=60,
                zorder=5,
                label="mask vs full, p < alpha",
                clip_on=False,
            )
        ax.set_xlabel("state s")
        ax.set_title(f"action {action}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("squared error of Q(s, a)")
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
