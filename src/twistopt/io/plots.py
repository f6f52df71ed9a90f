"""Journal-style plots of twist and strip moment against the stimulus (matplotlib, Agg)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from twistopt.io.files import save_figure_atomic


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.linewidth": 0.8, "lines.linewidth": 1.4,
                         "xtick.direction": "in", "ytick.direction": "in"})
    return plt


def plot_twist_and_moment(path: str | Path, curves: Sequence[dict], xlabel: str = "temperature T [K]",
                          title: str | None = None) -> Path:
    """Two panels: end twist [rad] and strip moment [N m] against the stimulus.

    Each curve is a dict with ``x``, ``twist_rad``, ``strip_moment_Nm`` and ``label``.
    """
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(7.0, 2.8))
    for c in curves:
        ax1.plot(c["x"], c["twist_rad"], label=c.get("label"))
        ax2.plot(c["x"], np.asarray(c["strip_moment_Nm"]) * 1e9, label=c.get("label"))
    ax1.set_xlabel(xlabel)
    ax1.set_ylabel(r"twist angle $\theta$ [rad]")
    ax2.set_xlabel(xlabel)
    ax2.set_ylabel(r"strip moment [nN$\cdot$m]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    if any(c.get("label") for c in curves):
        ax1.legend(fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out = save_figure_atomic(fig, path)
    plt.close(fig)
    return out


def plot_lines(path: str | Path, x, ys: dict, xlabel: str, ylabel: str, logy: bool = False) -> Path:
    """A single panel of labelled lines (convergence histories, sweeps)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for label, y in ys.items():
        ax.plot(x if not callable(x) else x(label), y, marker="o", ms=3, label=label)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    out = save_figure_atomic(fig, path)
    plt.close(fig)
    return out
