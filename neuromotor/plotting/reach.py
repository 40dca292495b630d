"""Figures of human-like reaches: hand paths side by side, speed profiles against minimum jerk.

Every ``plot_*`` function takes plain arrays and writes a PNG.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from ..analysis.reach import SPEED_THRESHOLD, minimum_jerk_fit
from . import plt, save
from .learning import _draw_reaches

__all__ = ["plot_reaches_side_by_side", "plot_speed_profiles"]


def plot_reaches_side_by_side(
    panels: Mapping[str, np.ndarray],
    targets_m: np.ndarray,
    start_m: np.ndarray,
    names: Sequence[str],
    path: str | Path,
    title: str = "",
) -> None:
    """Hand paths of the same targets under several tasks, one panel each.

    Args:
        panels: title -> (T + 1, K, 2) hand paths, m.
        targets_m: (K, 2) targets, m; start_m: (2,) the hand at S, m.
        names: K target labels ("" for none).
    """
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 5), squeeze=False)
    k = len(names)
    colors = plt.cm.tab10(np.arange(k) % 10) if k <= 10 else plt.cm.viridis(np.linspace(0, 1, k))
    for ax, (label, paths) in zip(axes[0], panels.items(), strict=True):
        _draw_reaches(ax, paths, targets_m, start_m, names, colors)
        for j in range(k):  # the straight line the reach should follow
            ax.plot(
                *zip(start_m * 100, targets_m[j] * 100, strict=True), color="0.8", lw=0.6, ls=":"
            )
        ax.set_title(label, fontsize=10)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save(fig, str(path))


def plot_speed_profiles(
    time_s: np.ndarray,
    speeds: Mapping[str, np.ndarray],
    names: Sequence[str],
    path: str | Path,
    threshold: float = SPEED_THRESHOLD,
    title: str = "",
) -> None:
    """Hand speed against time per target, each with its minimum-jerk profile dashed over it.

    Args:
        time_s: (T + 1,) time from the start of the execution, s.
        speeds: label -> (T + 1, K) hand speeds, m/s.
        names: K target names (one panel each).
        threshold: onset/end threshold of the fit (``analysis.reach.minimum_jerk_fit``).
    """
    k = len(names)
    cols = min(4, k)
    rows = -(-k // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 2.5 * rows), sharex=True, sharey=True, squeeze=False
    )
    t = torch.as_tensor(np.asarray(time_s, dtype=np.float64))
    for c, (label, v) in enumerate(speeds.items()):
        color = plt.cm.tab10(c % 10)
        ref, inside = minimum_jerk_fit(
            torch.as_tensor(np.asarray(v, dtype=np.float64)), t, threshold
        )
        ref = ref.numpy()
        for j in range(k):
            ax = axes.flat[j]
            ax.plot(time_s, v[:, j], color=color, lw=1.4, label=label)
            ax.plot(time_s, ref[:, j], color=color, lw=1, ls="--", label=f"{label}: minimum jerk")
    for j, ax in enumerate(axes.flat):
        if j >= k:
            ax.axis("off")
            continue
        ax.set_title(f"target {names[j]}", fontsize=9)
        if j % cols == 0:
            ax.set_ylabel("hand speed (m/s)")
        if j >= k - cols:
            ax.set_xlabel("time (s)")
    axes.flat[0].legend(fontsize=6)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save(fig, str(path))
