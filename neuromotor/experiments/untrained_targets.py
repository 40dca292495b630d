"""Untrained targets on the circle (Sec. IV-A-3, Fig. 6): the trained networks, no search.

``untrained_targets`` targets on the 14 cm circle, offset half a step so that none falls on a
learned target, are reached by each seed's trained preparation network (noise-free).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._context import Context, Figure, Row, check_int, pm, write_targets

NAME = "untrained_targets"
TITLE = "untrained targets on the circle (Fig. 6)"


@dataclass(frozen=True)
class UntrainedTargetsSettings:
    """Fig. 6's targets.

    Attributes:
        n_targets: targets on the circle, between the learned ones.
    """

    n_targets: int = 20

    def __post_init__(self) -> None:
        check_int("n_targets", self.n_targets, 1)

    @classmethod
    def quick(cls) -> UntrainedTargetsSettings:
        return cls()


Settings = UntrainedTargetsSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return []


def angles_deg(n: int) -> list[float]:
    """``n`` directions (deg) offset half a step, none on a learned target (45 deg apart)."""
    angles = [(k + 0.5) * 360.0 / n for k in range(n)]
    if any(abs((a / 45.0) - round(a / 45.0)) < 1e-9 for a in angles):
        angles = [a + 360.0 / (4 * n) for a in angles]
    return angles


def run(ctx: Context) -> dict:
    import json

    from ..analysis.evaluation import evaluate

    n = ctx.settings.untrained_targets.n_targets
    angles = angles_deg(n)
    f = write_targets(
        ctx.path("targets", "fig6_circle.csv"),
        [(a, 0.14) for a in angles],
        header=("angle_deg", "radius_m"),
    )
    out = {}
    for seed in ctx.seeds:
        res = ctx.path("fig6", f"seed{seed}.json")
        if res.exists():
            out[seed] = json.loads(res.read_text())
            continue
        out[seed] = evaluate(
            ctx.main_run(seed),
            f,
            res,
            figure=ctx.path("fig6", f"fig6_seed{seed}.png"),
            device=ctx.device,
        )
    errors = np.array([out[k]["final_error_mm"] for k in ctx.seeds])
    return {
        "n_targets": n,
        "angles_deg": angles,
        "mean_error_mm_per_seed": errors.mean(1).tolist(),
        "mean_error_mm": float(errors.mean()),
        "std_error_mm": float(errors.std()),
    }


def rows(r: dict, ctx: Context) -> list[Row]:
    F = r[NAME]
    return [
        Row(
            experiment=f"Untrained targets on the circle, {F['n_targets']} (Fig. 6)",
            paper="reached (no number given)",
            measured=pm(F["mean_error_mm"], F["std_error_mm"]),
            setting=f"seeds {', '.join(map(str, ctx.seeds))}",
            meets=None,
        )
    ]


FIGURES = (
    Figure(
        "fig6/fig6_seed{s}.png",
        "fig6_untrained_targets_seed{s}.png",
        "Fig. 6: reaches of the trained network to targets on the circle it was not trained on.",
        6.0,
    ),
)
