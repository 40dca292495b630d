"""Figures of generalization: latent coordinates of new targets (Fig. 9) and loss per CMA-ES
iteration (Figs. 10, 11).

The final reaches (Fig. 8) use ``plotting.learning.plot_reaches``. Every ``plot_*`` function
takes plain arrays and writes a PNG (matplotlib's Agg backend).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from . import plt, save

__all__ = ["plot_latent_coordinates", "plot_loss_per_iteration"]

_CM = 100.0  # m -> cm


def plot_latent_coordinates(
    w_star: np.ndarray,
    radius_m: np.ndarray,
    learned_W: np.ndarray,
    learned_names: Sequence[str],
    path: str | Path,
) -> None:
    """Fig. 9: optimal latent coordinates of new targets beside the learned ones.

    Args:
        w_star: (m, rho) latent coordinates found for the new targets (the first two axes are
            drawn; rho = 1 is drawn against zero).
        radius_m: (m,) distance of each new target from the start, m (the colour).
        learned_W: (n, rho) latent coordinates of the learned states.
        learned_names: n names of the learned targets.
    """
    w = np.asarray(w_star, dtype=float)
    L = np.asarray(learned_W, dtype=float)
    if w.shape[1] == 1:
        w = np.column_stack([w, np.zeros(len(w))])
        L = np.column_stack([L, np.zeros(len(L))])
    fig, ax = plt.subplots(figsize=(5.5, 4.8))
    sc = ax.scatter(w[:, 0], w[:, 1], c=np.asarray(radius_m) * _CM, cmap="viridis", s=18)
    fig.colorbar(sc, ax=ax, label="target distance from start (cm)")
    ax.plot(L[:, 0], L[:, 1], "k^", ms=7, mfc="none", label="learned states")
    for k, name in enumerate(learned_names):
        ax.annotate(name, L[k, :2], textcoords="offset points", xytext=(4, 4))
    ax.set(xlabel="latent axis 1", ylabel="latent axis 2", title="optimal latent coordinates w*")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, str(path))


def plot_loss_per_iteration(
    runs: Mapping[str, Sequence[np.ndarray]],
    path: str | Path,
    title: str = "",
    y_label: str = "best loss so far, mean over targets (m$^2$)",
) -> None:
    """Mean best loss per CMA-ES iteration (Fig. 10: idw vs random; Fig. 11: 4 vs 8 states).

    Args:
        runs: label -> list (one per seed) of (iterations,) curves; each seed is drawn thin,
            the geometric mean over seeds thick. Iterations are numbered from 1.
    """
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for c, (label, curves) in enumerate(runs.items()):
        color = plt.cm.tab10(c % 10)
        arr = np.asarray([np.asarray(cv, dtype=float) for cv in curves])
        it = np.arange(1, arr.shape[1] + 1)
        if len(arr) > 1:
            for cv in arr:
                ax.semilogy(it, cv, color=color, lw=0.7, alpha=0.5)
        mean = np.exp(np.log(np.clip(arr, 1e-300, None)).mean(axis=0))
        ax.semilogy(it, mean, color=color, lw=2, marker="o", ms=3, label=f"{label} ({len(arr)})")
    ax.set(xlabel="CMA-ES iteration", ylabel=y_label, title=title)
    ax.legend()
    fig.tight_layout()
    save(fig, str(path))
