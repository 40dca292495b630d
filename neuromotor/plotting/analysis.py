"""Figure of the fault-tolerance analysis: final hand deviation per eigenvector set (Fig. 12)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from . import plt, save

__all__ = ["plot_fault_tolerance"]


def plot_fault_tolerance(
    deviation_mm: Mapping[str, Sequence[float]],
    path: str | Path,
    title: str = "",
) -> None:
    """Fig. 12: mean final hand deviation against the eigenvector-set index, one line per norm.

    Args:
        deviation_mm: noise norm (label) -> (n_sets,) mean deviations, mm; set 1 holds the
            eigenvectors of the largest Gramian eigenvalues.
    """
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for c, (label, dev) in enumerate(deviation_mm.items()):
        dev = np.asarray(dev, dtype=float)
        sets = np.arange(1, len(dev) + 1)
        ax.plot(
            sets,
            dev,
            color=plt.cm.viridis(c / max(1, len(deviation_mm) - 1)),
            marker="o",
            ms=3,
            label=f"noise norm {label}",
        )
    ax.set(
        xlabel="eigenvector set (1 = largest Gramian eigenvalues)",
        ylabel="mean final hand deviation (mm)",
        title=title,
    )
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, str(path))
