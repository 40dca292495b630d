"""What every experiment of the reproduction shares: the run context, training jobs, target sets.

An experiment module (``neuromotor/experiments/*.py``) provides:

- ``NAME`` (the key of its results and of its settings in ``ReproduceSettings``) and ``TITLE``;
- ``Settings``: a frozen dataclass of what it runs (with a ``quick()`` classmethod);
- ``jobs(ctx) -> [(folder, TrainingConfig), ...]``: the training runs it needs (started early,
  in parallel, by ``reproduce``);
- ``run(ctx) -> dict``: its results (JSON-ready), reusing whatever a previous call finished;
- ``rows(results, ctx) -> [row, ...]``: its lines of the summary table (`Row`);
- ``FIGURES``: the figures to collect under the paper's numbering (`Figure`).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

__all__ = [
    "Context",
    "Figure",
    "Row",
    "TARGET_SAMPLE_SEED",
    "check_int",
    "curve_at",
    "train_job",
    "uniform_in_circle",
    "write_targets",
]

TARGET_SAMPLE_SEED = 2022
"""Seed of the 40 new targets drawn inside the circle (Figs. 8, 10, 11)."""


def check_int(name: str, v, minimum: int) -> None:
    """ValueError unless ``v`` is an integer >= ``minimum``."""
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")


@dataclass(frozen=True)
class Figure:
    """A figure of the reproduction.

    Attributes:
        source: path inside the run directory; ``{s}`` is replaced by each seed.
        name: file name under ``figures/`` (``{s}`` likewise).
        caption: one sentence saying what it shows (docs/results.md prints it).
        order: position in the paper's numbering (sorts Fig. 4 before Fig. 10).
    """

    source: str
    name: str
    caption: str
    order: float


@dataclass
class Row:
    """One line of the summary table.

    Attributes:
        experiment: what is measured (with the paper's figure number).
        paper: the paper's number or claim.
        measured: ours.
        setting: seeds, budgets, times.
        meets: True / False when the paper gives a mark to meet, None otherwise. A True needs
            every seed to meet the mark.
    """

    experiment: str
    paper: str
    measured: str
    setting: str
    meets: bool | None

    def as_dict(self) -> dict:
        return dict(vars(self))


@dataclass
class Context:
    """A reproduction in progress: where it writes, what it runs, and what it found so far.

    Attributes:
        out: the run directory.
        settings: the ``ReproduceSettings``.
        log: where step messages go.
        progress: show progress bars.
        device: torch device of rollouts and training.
        results: experiment name -> its results (filled as the steps run).
        futures: training folder -> future of a job already submitted to a worker.
    """

    out: Path
    settings: object
    log: Callable[[str], None]
    progress: bool
    device: torch.device
    results: dict = field(default_factory=dict)
    futures: dict = field(default_factory=dict)

    @property
    def seeds(self) -> tuple[int, ...]:
        return self.settings.seeds

    def path(self, *parts: str) -> Path:
        """``out/parts...``, its parent folder created."""
        p = self.out.joinpath(*parts)
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def train(self, folder: str, config) -> dict:
        """Train ``config`` into ``out/folder``: skipped when finished, resumed when interrupted.

        Returns:
            the run's ``metrics.json`` dict.
        """
        from ..training import CHECKPOINT, METRICS

        d = self.out / folder
        if (d / METRICS).exists():
            self.log(f"  {folder}: done, reusing {METRICS}")
            return json.loads((d / METRICS).read_text())
        if folder in self.futures:
            self.log(f"  {folder}: waiting for its worker")
            return self.futures.pop(folder).result()
        self.log(f"  {folder}: {'resuming' if (d / CHECKPOINT).exists() else 'training'}")
        return train_job(str(d), config.to_dict(), str(self.device), self.progress, None)

    def main_run(self, seed: int) -> Path:
        """Folder of the main node-perturbation run of ``seed`` (motion learning)."""
        return self.out / f"learning/np-two-rnn-seed{seed}"


def train_job(folder: str, config: dict, device: str, progress: bool, position) -> dict:
    """One training run (top level, so that worker processes can run it): resumed if begun."""
    from ..training import CHECKPOINT, TrainingConfig, train

    torch.set_num_threads(1)
    d = Path(folder)
    return train(
        TrainingConfig.from_dict(config),
        d,
        resume=(d / CHECKPOINT).exists(),
        progress=progress,
        device=device,
        bar_position=position,
    )


def write_targets(path: Path, rows: Sequence[tuple[float, float]], header=("x_m", "y_m")) -> Path:
    """A targets CSV (``x_m,y_m`` or ``angle_deg,radius_m``) for ``evaluate``/``generalize``."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([[f"{a:.10g}", f"{b:.10g}"] for a, b in rows])
    return path


def uniform_in_circle(n: int, radius: float, seed: int) -> list[tuple[float, float]]:
    """``n`` points uniform in area inside a circle: ``(angle_deg, radius_m)`` pairs."""
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, 2, generator=g, dtype=torch.float64)
    r, a = radius * u[:, 0].sqrt(), 2 * math.pi * u[:, 1]
    return [(math.degrees(float(ai)) % 360.0, float(ri)) for ai, ri in zip(a, r, strict=True)]


def curve_at(curve: list, episode: float) -> float:
    """Mean loss of an ``[[episode, loss], ...]`` curve at ``episode`` (interpolated in log)."""
    c = np.asarray(curve, dtype=float)
    return float(np.exp(np.interp(episode, c[:, 0], np.log(c[:, 1]))))


def pm(mean: float, std: float) -> str:
    """``"m +- s mm"``."""
    return f"{mean:.2f} +- {std:.2f} mm"
