"""Fault tolerance (Sec. IV-C, Fig. 12): noise along the observability-Gramian eigenvectors.

On the first seed's main run, with the paper's Gramian (``fault-tolerance/``) and with the
Gramian linearized along the reaches (``fault-tolerance-trajectory/``); see
``neuromotor.analysis.fault_tolerance``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from ._context import Context, Figure, Row

NAME = "fault_tolerance"
TITLE = "fault tolerance (Fig. 12)"
LABELS = {
    "linearized": "paper's Gramian (slope 0.8)",
    "trajectory": "Gramian linearized along the reaches",
}


@dataclass(frozen=True)
class FaultToleranceSettings:
    """Fig. 12's analysis.

    Attributes:
        norms: noise norms (units of the membrane potentials).
        targets: learned targets perturbed (8, 4, 2 or 1).
    """

    norms: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    targets: int = 8

    def __post_init__(self) -> None:
        if not self.norms or any(not n > 0 for n in self.norms):
            raise ValueError(f"norms must be positive, got {self.norms!r}")
        if self.targets not in (1, 2, 4, 8):
            raise ValueError(f"targets must be 1, 2, 4 or 8, got {self.targets!r}")

    @classmethod
    def quick(cls) -> FaultToleranceSettings:
        return cls(norms=(1.0, 4.0), targets=2)


Settings = FaultToleranceSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return []


def _folder(gramian: str) -> str:
    return "fault-tolerance" if gramian == "linearized" else f"fault-tolerance-{gramian}"


def run(ctx: Context) -> dict:
    from ..analysis.fault_tolerance import GRAMIANS, RESULTS, fault_tolerance

    s = ctx.settings.fault_tolerance
    summary = {}
    for gramian in GRAMIANS:  # the paper's, then the one linearized along the reaches
        d = ctx.out / _folder(gramian)
        if (d / RESULTS).exists():
            r = json.loads((d / RESULTS).read_text())
        else:
            r = fault_tolerance(
                ctx.main_run(ctx.seeds[0]),
                d,
                norms=s.norms,
                n_targets=s.targets,
                gramian=gramian,
                device=ctx.device,
            )
        rhos = {k: v["rho"] for k, v in r["spearman"].items()}
        summary[gramian] = {
            "training_seed": r["training_seed"],
            "spearman_rho": rhos,
            "grows_with_norm": r["grows_with_norm"],
            "mean_deviation_mm": r["mean_deviation_mm"],
            "falls_with_set": bool(all(v <= -0.8 for v in rhos.values())),
        }
    return summary


def rows(r: dict, ctx: Context) -> list[Row]:
    F = r[NAME]
    return [
        Row(
            experiment="Fault tolerance: deviation falls with the eigenvector set (Fig. 12), "
            + label,
            paper="falls with the set index, grows with the noise",
            measured="Spearman rho per norm "
            + ", ".join(f"{k}: {v:.2f}" for k, v in F[g]["spearman_rho"].items())
            + f"; grows with norm: {'yes' if F[g]['grows_with_norm'] else 'no'}",
            setting=f"training seed {F[g]['training_seed']}",
            meets=F[g]["falls_with_set"] and F[g]["grows_with_norm"],
        )
        for g, label in LABELS.items()
        if g in F
    ]


FIGURES = (
    Figure(
        "fault-tolerance/fig12_fault_tolerance.png",
        "fig12_fault_tolerance.png",
        "Fig. 12 with the paper's Gramian: mean final hand deviation against the eigenvector "
        "set, one line per noise norm.",
        12.0,
    ),
    Figure(
        "fault-tolerance-trajectory/fig12_fault_tolerance.png",
        "fig12_fault_tolerance_trajectory.png",
        "Fig. 12 with the Gramian linearized along the reaches (a deviation).",
        12.1,
    ),
)
