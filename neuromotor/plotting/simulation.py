"""Figure of one forward simulation (``neuromotor simulate --plot``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from . import plt, save

__all__ = ["plot_simulation"]


def plot_simulation(table: Mapping[str, np.ndarray], muscle_names: Sequence[str], path: str):
    """Joint angles, activations, tendon forces and the hand path of one simulation."""
    t = table["time_s"]
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    ax[0, 0].plot(t, table["shoulder_elv_deg"], label="shoulder_elv")
    ax[0, 0].plot(t, table["elbow_flexion_deg"], label="elbow_flexion")
    ax[0, 0].set(xlabel="time (s)", ylabel="joint angle (deg)", title="Joint angles")
    ax[0, 0].legend()
    for name in muscle_names:
        ax[0, 1].plot(t, table[f"{name}_activation"], label=name)
        ax[1, 0].plot(t, table[f"{name}_tendon_force_N"], label=name)
    ax[0, 1].set(xlabel="time (s)", ylabel="activation", title="Muscle activations")
    ax[1, 0].set(xlabel="time (s)", ylabel="tendon force (N)", title="Tendon forces")
    ax[1, 0].legend(fontsize=7, ncol=3)
    ax[1, 1].plot(table["hand_x_m"] * 100, table["hand_y_m"] * 100)
    ax[1, 1].plot(table["hand_x_m"][0] * 100, table["hand_y_m"][0] * 100, "ko", label="start")
    ax[1, 1].set(xlabel="hand x, anterior (cm)", ylabel="hand y, superior (cm)", title="Hand path")
    ax[1, 1].set_aspect("equal", adjustable="datalim")
    ax[1, 1].legend()
    fig.tight_layout()
    save(fig, path)
