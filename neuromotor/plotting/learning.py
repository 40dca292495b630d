"""Figures of motion learning: loss curves and final reaches (Fig. 4, Fig. 7), membrane
potentials through preparation and execution (Fig. 5), and learner comparisons.

Every ``plot_*`` function takes plain arrays and writes a PNG (matplotlib's Agg backend);
``write_training_figures`` makes the figures of one training run from its objects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from . import plt, save

__all__ = [
    "plot_learning",
    "plot_potentials",
    "plot_reaches",
    "plot_loss_comparison",
    "plot_learner_comparison",
    "plot_learner_bands",
    "recorded_reaches",
    "write_training_figures",
]

_CM = 100.0  # m -> cm on the hand plots


def plot_learning(
    episodes: np.ndarray,
    loss_per_target: np.ndarray,
    hand_paths_m: np.ndarray,
    targets_m: np.ndarray,
    start_m: np.ndarray,
    names: Sequence[str],
    path: str | Path,
    title: str = "",
) -> None:
    """Fig. 4: (a) noise-free loss per target against episodes; (b) the final hand paths.

    Args:
        episodes: (E,) episode counts of the evaluations.
        loss_per_target: (E, K) loss eq. (32), m^2.
        hand_paths_m: (T + 1, K, 2) hand positions of the final noise-free reaches, m.
        targets_m: (K, 2) targets, m; start_m: (2,) the hand at S, m.
        names: K target names.
    """
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    colors = plt.cm.tab10(np.arange(len(names)) % 10)
    for k, name in enumerate(names):
        ax[0].semilogy(episodes, loss_per_target[:, k], color=colors[k], lw=1, label=name)
    ax[0].semilogy(episodes, loss_per_target.mean(1), "k", lw=2, label="mean")
    ax[0].set(xlabel="episode", ylabel="loss eq. (32) (m$^2$)", title="(a) noise-free loss")
    ax[0].legend(fontsize=7, ncol=3)
    _draw_reaches(ax[1], hand_paths_m, targets_m, start_m, names, colors)
    ax[1].set_title("(b) final reaches")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save(fig, str(path))


def _draw_reaches(ax, hand_paths_m, targets_m, start_m, names, colors) -> None:
    circle = np.linspace(0, 2 * np.pi, 200)
    radius = float(np.linalg.norm(targets_m - start_m, axis=1).max())
    ax.plot(
        (start_m[0] + radius * np.cos(circle)) * _CM,
        (start_m[1] + radius * np.sin(circle)) * _CM,
        color="0.85",
        lw=1,
    )
    for k, name in enumerate(names):
        ax.plot(hand_paths_m[:, k, 0] * _CM, hand_paths_m[:, k, 1] * _CM, color=colors[k])
        ax.plot(targets_m[k, 0] * _CM, targets_m[k, 1] * _CM, "o", mfc="none", color=colors[k])
        ax.annotate(name, targets_m[k] * _CM, textcoords="offset points", xytext=(5, 5))
    ax.plot(start_m[0] * _CM, start_m[1] * _CM, "ks")
    ax.set(xlabel="x, anterior (cm)", ylabel="y, superior (cm)")
    ax.set_aspect("equal", adjustable="datalim")


def plot_reaches(
    hand_paths_m: np.ndarray,
    targets_m: np.ndarray,
    start_m: np.ndarray,
    names: Sequence[str],
    path: str | Path,
    title: str = "",
) -> None:
    """Hand paths of reaches to K targets (Fig. 6): paths (T + 1, K, 2), targets (K, 2), m."""
    fig, ax = plt.subplots(figsize=(5.5, 5))
    colors = plt.cm.viridis(np.linspace(0, 1, len(names)))
    _draw_reaches(ax, hand_paths_m, targets_m, start_m, names, colors)
    ax.set_title(title)
    fig.tight_layout()
    save(fig, str(path))


def plot_potentials(
    time_s: np.ndarray,
    potentials: np.ndarray,
    switch_s: float,
    names: Sequence[str],
    neurons: Sequence[int],
    path: str | Path,
) -> None:
    """Fig. 5: membrane potentials of some neurons through preparation and execution.

    Args:
        time_s: (S,) time, s (0 at the start of the preparation).
        potentials: (S, P, n) potentials of n neurons for P targets (x_p, then x_e).
        switch_s: the time execution starts, s (a dashed line).
        names: P target names; neurons: n neuron indices (legend).
    """
    P = potentials.shape[1]
    fig, axes = plt.subplots(1, P, figsize=(3.3 * P, 3.4), sharey=True, squeeze=False)
    for j, ax in enumerate(axes[0]):
        for i, n in enumerate(neurons):
            ax.plot(time_s, potentials[:, j, i], lw=1, label=f"#{n}")
        ax.axvline(switch_s, color="k", ls="--", lw=0.8)
        ax.set(xlabel="time (s)", title=f"target {names[j]}")
    axes[0, 0].set_ylabel("membrane potential x")
    axes[0, -1].legend(fontsize=6)
    fig.tight_layout()
    save(fig, str(path))


def _draw_loss_curves(ax, runs, x_label: str, y_label: str, log_x: bool = False) -> None:
    """Each seed thin, the geometric mean over seeds (on the first seed's x grid) thick."""
    for c, (label, curves) in enumerate(runs.items()):
        if log_x:  # x = 0 (the evaluation before training) has no place on a log axis
            curves = [np.asarray(cv, dtype=float)[np.asarray(cv)[:, 0] > 0] for cv in curves]
        color = plt.cm.tab10(c % 10)
        for cv in curves:
            cv = np.asarray(cv, dtype=float)
            ax.semilogy(cv[:, 0], cv[:, 1], color=color, lw=0.7, alpha=0.5)
        grid = np.asarray(curves[0], dtype=float)[:, 0]
        logs = [
            np.interp(grid, np.asarray(cv, dtype=float)[:, 0], np.log(np.asarray(cv)[:, 1]))
            for cv in curves
        ]
        ax.semilogy(
            grid,
            np.exp(np.mean(logs, axis=0)),
            color=color,
            lw=2,
            label=f"{label} ({len(curves)} seed{'s' if len(curves) > 1 else ''})",
        )
    ax.set(xlabel=x_label, ylabel=y_label)
    ax.legend(fontsize=8)


def plot_loss_comparison(
    runs: Mapping[str, Sequence[np.ndarray]],
    path: str | Path,
    x_label: str = "episode",
    y_label: str = "mean noise-free loss (m$^2$)",
    title: str = "",
) -> None:
    """Loss curves of several learners or networks (Fig. 7).

    Args:
        runs: label -> list (one per seed) of (E, 2) arrays ``[x, mean loss]`` (x: episodes or
            seconds); each seed is drawn thin, the geometric mean over seeds (on the x grid of
            the first seed, interpolated) thick.
    """
    fig, ax = plt.subplots(figsize=(6, 4.2))
    _draw_loss_curves(ax, runs, x_label, y_label)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save(fig, str(path))


def plot_learner_comparison(
    by_episode: Mapping[str, Sequence[np.ndarray]],
    by_time: Mapping[str, Sequence[np.ndarray]],
    path: str | Path,
    y_label: str = "mean noise-free loss (m$^2$)",
) -> None:
    """Two panels: loss against episodes and against wall-clock time (BPTT vs node perturbation).

    Args:
        by_episode: label -> list (per seed) of (E, 2) arrays ``[episode, mean loss]``.
        by_time: label -> list (per seed) of (E, 2) arrays ``[wall time s, mean loss]``.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    _draw_loss_curves(axes[0], by_episode, "episode", y_label, log_x=True)
    _draw_loss_curves(axes[1], by_time, "wall-clock time (s)", y_label, log_x=True)
    for ax in axes:
        ax.set_xscale("log")
    axes[0].set_title("per episode", fontsize=10)
    axes[1].set_title("per second of training", fontsize=10)
    fig.tight_layout()
    save(fig, str(path))


def _bands(curves: Sequence[np.ndarray], n: int = 200):
    """Median, min and max over seeds of log-interpolated curves on a shared log-spaced grid.

    The grid spans the x range every seed covers (x > 0), so no seed is extrapolated.
    """
    curves = [np.asarray(c, dtype=float) for c in curves]
    curves = [c[c[:, 0] > 0] for c in curves]
    lo = max(c[0, 0] for c in curves)
    hi = min(c[-1, 0] for c in curves)
    grid = np.geomspace(lo, hi, n) if hi > lo else np.array([lo])
    logs = np.array([np.interp(grid, c[:, 0], np.log(c[:, 1])) for c in curves])
    return grid, np.exp(np.median(logs, 0)), np.exp(logs.min(0)), np.exp(logs.max(0))


def plot_learner_bands(
    by_episode: Mapping[str, Sequence[np.ndarray]],
    by_time: Mapping[str, Sequence[np.ndarray]],
    path: str | Path,
    y_label: str = "mean noise-free error over the targets (mm)",
    level_mm: float | None = 1.0,
    title: str = "",
) -> None:
    """Two log-log panels, error against episodes and against wall time: median and range.

    Args:
        by_episode: label -> list (per seed) of (E, 2) arrays ``[episode, mean error mm]``.
        by_time: label -> list (per seed) of (E, 2) arrays ``[wall time s, mean error mm]``.
        path: the PNG written.
        level_mm: a dotted horizontal line at this error (None: none).
    """
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.3), sharey=True)
    for ax, runs, x_label in (
        (axes[0], by_episode, "episodes (rollouts of one target)"),
        (axes[1], by_time, "wall-clock time of the run (s)"),
    ):
        for c, (label, curves) in enumerate(runs.items()):
            color = plt.cm.tab10(c % 10)
            grid, med, low, high = _bands(curves)
            ax.fill_between(grid, low, high, color=color, alpha=0.2, lw=0)
            n = len(curves)
            ax.plot(grid, med, color=color, lw=2, label=f"{label}: median, range of {n} seeds")
        if level_mm is not None:
            ax.axhline(level_mm, color="k", ls=":", lw=1)
        ax.set(xscale="log", yscale="log", xlabel=x_label)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel(y_label)
    axes[0].legend(fontsize=8)
    axes[0].set_title("per episode", fontsize=10)
    axes[1].set_title("per second", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save(fig, str(path))


def recorded_reaches(setup, targets: torch.Tensor | None = None):
    """Noise-free reaches with everything recorded.

    Returns:
        x_p: (P + 1, K, N) preparation potentials; reach: ``rollout.Reach`` (execution potentials
        x_e (E + 1, K, N), excitations, the arm's trajectory).
    """
    targets = setup.targets if targets is None else targets.to(setup.net.J_p)
    with torch.no_grad():
        x_p = setup.net(setup.task.input(targets))
        reach = setup.reacher.reach(x_p[-1])
    return x_p, reach


def write_training_figures(setup, loop: dict, out_dir: str | Path, n_neurons: int = 6) -> None:
    """``fig4_learning.png`` and ``fig5_potentials.png`` of a training run."""
    out_dir = Path(out_dir)
    curve = loop["eval_curve"]
    episodes = np.array([e["episode"] for e in curve])
    losses = np.array([e["loss"] for e in curve])
    x_p, reach = recorded_reaches(setup)
    names = setup.task.target_names
    plot_learning(
        episodes,
        losses,
        reach.trajectory.hand_position_m.cpu().numpy(),
        setup.targets.cpu().numpy(),
        setup.task.start_hand(dtype=torch.float64).cpu().numpy(),
        names,
        out_dir / "fig4_learning.png",
        title=f"final mean error {curve[-1]['mean_error_mm']:.2f} mm",
    )
    pick = [k for k, n in enumerate(names) if n in "ACEG"] or list(range(min(4, len(names))))
    x = torch.cat([x_p, reach.x_e[1:]], dim=0)[:, pick].cpu().numpy()  # x_e[0] = x_p[-1]
    spread = x_p[:, pick].std(dim=1).mean(0)  # neurons whose preparation differs most by target
    neurons = torch.argsort(spread, descending=True)[:n_neurons].sort().values.tolist()
    dt = setup.exec_net.dt_s
    t = np.arange(x.shape[0]) * dt
    plot_potentials(
        t,
        x[:, :, neurons],
        (x_p.shape[0] - 1) * dt,
        [names[k] for k in pick],
        neurons,
        out_dir / "fig5_potentials.png",
    )
