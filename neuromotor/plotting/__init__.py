"""Figures: ``simulation`` (one forward simulation), ``learning`` (Figs. 4-7 and learner
comparisons), ``generalization`` (Figs. 9-11), ``analysis`` (Fig. 12). Every ``plot_*`` function
takes plain arrays and writes a PNG.

The backend is left to matplotlib (Agg on a machine without a display), so importing the library
in a notebook keeps inline figures; every figure is closed after it is saved.
"""

from __future__ import annotations

import matplotlib.pyplot as plt

__all__ = ["plt", "save"]


def save(fig, path: str) -> None:
    """Save and close a figure."""
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
