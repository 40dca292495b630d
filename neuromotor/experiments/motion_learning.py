"""Motion learning (Sec. IV-A-2, Figs. 4-5): the default training, one run per seed.

Each seed trains the two-RNN network with the default node-perturbation rule
(``TrainingConfig.make("node-perturbation", "two-rnn")``) into ``learning/np-two-rnn-seed{s}``;
Figs. 4-5 of each run are written in its folder. Every later experiment that needs a trained
network uses these runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._context import Context, Figure, Row, check_int, pm

NAME = "learning"
TITLE = "motion learning (Figs. 4-5)"


@dataclass(frozen=True)
class MotionLearningSettings:
    """The main training runs.

    Attributes:
        episodes: budget of each run, episodes.
        stop_at_error_mm: end a run early once its noise-free mean error is at most this
            (None: spend the budget).
        eval_every: episodes between noise-free evaluations.
    """

    episodes: int = 420_000
    stop_at_error_mm: float | None = None
    eval_every: int = 10_000

    def __post_init__(self) -> None:
        check_int("episodes", self.episodes, 1)
        check_int("eval_every", self.eval_every, 1)
        if self.stop_at_error_mm is not None and not self.stop_at_error_mm > 0:
            raise ValueError(f"stop_at_error_mm must be positive, got {self.stop_at_error_mm!r}")

    @classmethod
    def quick(cls) -> MotionLearningSettings:
        return cls(episodes=7_920, eval_every=2_640)


def config(ctx: Context, seed: int):
    """The main run's ``TrainingConfig`` for ``seed``."""
    from ..training import TrainingConfig

    s = ctx.settings.learning
    return TrainingConfig.make(
        "node-perturbation",
        "two-rnn",
        seed=seed,
        episodes=s.episodes,
        eval_every=s.eval_every,
        stop_at_error_mm=s.stop_at_error_mm,
        compile_plant=ctx.settings.compile_plant,
    )


Settings = MotionLearningSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return [(f"learning/np-two-rnn-seed{seed}", config(ctx, seed)) for seed in ctx.seeds]


def run(ctx: Context) -> dict:
    runs = {seed: ctx.train(f, c) for seed, (f, c) in zip(ctx.seeds, jobs(ctx), strict=True)}
    errors = np.array([runs[k]["final_error_mm"] for k in ctx.seeds])  # (seeds, targets)
    return {
        "seeds": list(ctx.seeds),
        "episodes": [runs[k]["episodes"] for k in ctx.seeds],
        "wall_time_s": [runs[k]["wall_time_s"] for k in ctx.seeds],
        "episodes_per_s": [runs[k]["episodes_per_s"] for k in ctx.seeds],
        "mean_error_mm_per_seed": errors.mean(1).tolist(),
        "std_error_mm_per_seed": errors.std(1).tolist(),
        "mean_error_mm": float(errors.mean()),
        "std_error_mm": float(errors.std()),
        "first_episode_below_mm": [runs[k]["first_episode_below_mm"] for k in ctx.seeds],
        "final_error_mm": errors.tolist(),
        "exec_floor_mean_mm": [runs[k].get("exec_floor_mean_mm") for k in ctx.seeds],
    }


def rows(r: dict, ctx: Context) -> list[Row]:
    L = r[NAME]
    seeds = ", ".join(map(str, L["seeds"]))
    per_seed = ", ".join(f"{e:.2f}" for e in L["mean_error_mm_per_seed"])
    return [
        Row(
            experiment="Motion learning, 8 targets (Fig. 4)",
            paper="1.60 +- 0.83 mm",
            measured=f"{pm(L['mean_error_mm'], L['std_error_mm'])} (per seed {per_seed})",
            setting=f"seeds {seeds}; episodes {', '.join(map(str, L['episodes']))}; wall "
            + ", ".join(f"{t:.0f} s" for t in L["wall_time_s"]),
            meets=all(e <= 1.60 for e in L["mean_error_mm_per_seed"]),
        )
    ]


FIGURES = (
    Figure(
        "learning/np-two-rnn-seed{s}/fig4_learning.png",
        "fig4_learning_seed{s}.png",
        "Fig. 4: noise-free loss per target against episodes, and the final reaches to A-H.",
        4.0,
    ),
    Figure(
        "learning/np-two-rnn-seed{s}/fig5_potentials.png",
        "fig5_potentials_seed{s}.png",
        "Fig. 5: membrane potentials of six neurons through preparation and execution, "
        "targets A, C, E, G.",
        5.0,
    ),
)
