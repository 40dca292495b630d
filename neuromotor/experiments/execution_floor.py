"""The execution network's floor (not in the paper): x_e(0) optimized directly per target.

Table II as written against the chosen initialization (first seed), and the chosen one for every
seed (``neuromotor.analysis.floor``); the floor bounds what any learning rule can reach.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from ._context import Context, Row, check_int

NAME = "floor"
TITLE = "execution-network floor"


@dataclass(frozen=True)
class FloorSettings:
    """The floor runs.

    Attributes:
        iterations: Levenberg-Marquardt iterations (None: the optimizer's default).
    """

    iterations: int | None = None

    def __post_init__(self) -> None:
        if self.iterations is not None:
            check_int("iterations", self.iterations, 1)

    @classmethod
    def quick(cls) -> FloorSettings:
        return cls(iterations=1)


Settings = FloorSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return []


def run(ctx: Context) -> dict:
    from ..analysis.floor import run_exec_floor

    s = ctx.settings.floor
    out = {}
    todo = [("table2", ctx.seeds[0])] + [("default", seed) for seed in ctx.seeds]
    for init, seed in todo:
        p = ctx.path("floor", f"{init}-seed{seed}.json")
        if p.exists():
            r = json.loads(p.read_text())
        else:
            ctx.log(f"  floor: {init}, seed {seed}")
            r = run_exec_floor(seed, p, init, iterations=s.iterations)
        out[f"{init}-seed{seed}"] = {
            "init": init,
            "seed": seed,
            "mean_error_mm": r["mean_error_mm"],
            "final_error_mm": r["final_error_mm"],
            "wall_time_s": r["wall_time_s"],
        }
    return out


def rows(r: dict, ctx: Context) -> list[Row]:
    fl = r[NAME]
    return [
        Row(
            experiment="Execution-network floor (optimized x_e(0))",
            paper="(not in the paper)",
            measured="; ".join(f"{k}: {v['mean_error_mm']:.4f} mm" for k, v in fl.items()),
            setting="Levenberg-Marquardt on x_e(0), 8 targets",
            meets=None,
        )
    ]


FIGURES = ()
