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

__all__ = [
    "plot_latent_coordinates",
    "plot_loss_per_iteration",
    "plot_library_map",
    "plot_error_vs_rollouts",
    "plot_zero_shot_vs_library_size",
    "plot_error_vs_latent_dim",
]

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
    x_label: str = "CMA-ES iteration",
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
    ax.set(xlabel=x_label, ylabel=y_label, title=title)
    ax.legend()
    fig.tight_layout()
    save(fig, str(path))


def plot_library_map(
    hand_pos_m: np.ndarray,
    source: np.ndarray,
    source_names: Sequence[str],
    targets_m: np.ndarray,
    start_m: np.ndarray,
    radius_m: float,
    path: str | Path,
    title: str = "",
) -> None:
    """Where the library's reaches end, over the workspace, coloured by where they came from.

    Args:
        hand_pos_m: (K, 2) final hand positions of the entries, m.
        source: (K,) index into ``source_names`` of each entry.
        source_names: names of the sources (e.g. learned, sweep, solved).
        targets_m: (m, 2) new targets, m (stars).
        start_m: (2,) hand at the start posture, m.
        radius_m: radius of the learned targets' circle, m (drawn around the start).
    """
    p = np.asarray(hand_pos_m, dtype=float) * _CM
    src = np.asarray(source)
    fig, ax = plt.subplots(figsize=(6, 5.2))
    th = np.linspace(0, 2 * np.pi, 200)
    s0 = np.asarray(start_m, dtype=float) * _CM
    ax.plot(s0[0] + radius_m * _CM * np.cos(th), s0[1] + radius_m * _CM * np.sin(th), color="0.8")
    styles = {0: ("k", "^", 40), 1: ("C0", ".", 8), 2: ("C1", "o", 12)}
    for i, name in enumerate(source_names):
        sel = src == i
        if sel.any():
            c, mk, size = styles.get(i, (f"C{i}", ".", 8))
            ax.scatter(p[sel, 0], p[sel, 1], s=size, c=c, marker=mk, label=f"{name} ({sel.sum()})")
    t = np.asarray(targets_m, dtype=float) * _CM
    ax.scatter(t[:, 0], t[:, 1], s=30, marker="*", c="C3", label="new targets")
    ax.plot(*s0, "ks", label="start")
    ax.set(xlabel="x, anterior (cm)", ylabel="y, superior (cm)", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    save(fig, str(path))


def plot_error_vs_rollouts(
    curves: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    path: str | Path,
    title: str = "",
) -> None:
    """Mean final error of the best candidate so far against the rollouts spent per target.

    Args:
        curves: label -> list (one per seed) of ``(rollouts_per_target, mean_error_mm)`` pairs of
            equal-length arrays (rollout-equivalents, sweep share included). Seeds are thin,
            their mean thick.
    """
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for c, (label, runs) in enumerate(curves.items()):
        color = plt.cm.tab10(c % 10)
        xs = np.asarray([np.asarray(x, dtype=float) for x, _ in runs])
        ys = np.asarray([np.asarray(y, dtype=float) for _, y in runs])
        for x, y in zip(xs, ys, strict=True):
            ax.loglog(x, y, color=color, lw=0.7, alpha=0.4)
        ax.loglog(xs.mean(0), ys.mean(0), color=color, lw=2, marker="o", ms=3, label=label)
    ax.axvline(100, color="0.6", ls=":", lw=1)
    ax.set(
        xlabel="rollouts per target (rollout-equivalents, sweep share included)",
        ylabel="mean final error (mm)",
        title=title,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, str(path))


def plot_zero_shot_vs_library_size(
    sizes: Sequence[Sequence[float]],
    errors_mm: Sequence[Sequence[float]],
    labels: Sequence[str],
    path: str | Path,
    title: str = "",
) -> None:
    """Zero-shot error (no search) against the library's size, one line per seed.

    Args:
        sizes: per seed, the library sizes (entries).
        errors_mm: per seed, the mean zero-shot error at each size, mm.
        labels: per point, what the library holds (e.g. "learned", "+ sweep", "+ 40 solved").
    """
    fig, ax = plt.subplots(figsize=(6.2, 4.2))
    for i, (x, y) in enumerate(zip(sizes, errors_mm, strict=True)):
        ax.loglog(x, y, marker="o", lw=1.2, label=f"seed {i}" if len(sizes) > 1 else None)
    x0 = np.asarray(sizes[0], dtype=float)
    y0 = np.asarray(errors_mm[0], dtype=float)
    for xi, yi, lab in zip(x0, y0, labels, strict=True):
        ax.annotate(lab, (xi, yi), textcoords="offset points", xytext=(4, 6), fontsize=7)
    ax.set(xlabel="library size (entries)", ylabel="mean zero-shot error (mm)", title=title)
    if len(sizes) > 1:
        ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, str(path))


def plot_error_vs_latent_dim(
    rhos: Sequence[int],
    errors_mm: Mapping[str, Sequence[Sequence[float]]],
    path: str | Path,
    title: str = "",
) -> None:
    """Mean final error against the latent dimension, per method (seeds thin, mean thick).

    Args:
        rhos: the latent dimensions.
        errors_mm: method label -> per seed, the mean error at each rho, mm.
    """
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for c, (label, runs) in enumerate(errors_mm.items()):
        color = plt.cm.tab10(c % 10)
        arr = np.asarray(runs, dtype=float)
        for row in arr:
            ax.semilogy(rhos, row, color=color, lw=0.7, alpha=0.4)
        ax.semilogy(rhos, arr.mean(0), color=color, lw=2, marker="o", label=label)
    ax.set(xlabel=r"latent dimension $\rho$", ylabel="mean final error (mm)", title=title)
    ax.set_xticks(list(rhos))
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, str(path))
