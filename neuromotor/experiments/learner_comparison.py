"""BPTT against node perturbation (not in the paper): the same network trained by gradients.

For each seed, ``bptt/seed{s}`` trains the preparation network by backpropagation through the
plant (``TrainingConfig.make("bptt")``); its curves are set beside the main node-perturbation
runs of motion learning, against episodes and against wall time.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ._context import Context, Figure, Row, check_int

NAME = "bptt"
TITLE = "BPTT against node perturbation"


@dataclass(frozen=True)
class LearnerComparisonSettings:
    """The BPTT runs.

    Attributes:
        episodes: budget of each BPTT run, episodes.
    """

    episodes: int = 8_000

    def __post_init__(self) -> None:
        check_int("episodes", self.episodes, 1)

    @classmethod
    def quick(cls) -> LearnerComparisonSettings:
        return cls(episodes=48)


def config(ctx: Context, seed: int):
    from ..training import TrainingConfig

    E = ctx.settings.bptt.episodes
    return TrainingConfig.make(
        "bptt",
        seed=seed,
        episodes=E,
        eval_every=max(8, E // 25),
        floor_iterations=0,
        compile_plant=ctx.settings.compile_plant,
    )


Settings = LearnerComparisonSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return [(f"bptt/seed{seed}", config(ctx, seed)) for seed in ctx.seeds]


def _eval_xy(metrics: dict, key: str) -> np.ndarray:
    return np.array([[e[key], e["mean_loss"]] for e in metrics["eval_curve"]], dtype=float)


def run(ctx: Context) -> dict:
    from ..plotting.learning import plot_learner_comparison

    learners = {"BPTT": [], "node perturbation": []}
    for seed in ctx.seeds:
        learners["BPTT"].append(ctx.train(f"bptt/seed{seed}", config(ctx, seed)))
        main = ctx.main_run(seed) / "metrics.json"
        learners["node perturbation"].append(json.loads(main.read_text()))
    summary = {
        label: [
            {
                "episodes": m["episodes"],
                "wall_time_s": m["wall_time_s"],
                "mean_error_mm": m["mean_error_mm"],
                "first_episode_below_mm": m["first_episode_below_mm"],
                "episodes_per_s": m["episodes_per_s"],
            }
            for m in ms
        ]
        for label, ms in learners.items()
    }
    plot_learner_comparison(
        {k: [_eval_xy(m, "episode") for m in v] for k, v in learners.items()},
        {k: [_eval_xy(m, "wall_time_s") for m in v] for k, v in learners.items()},
        ctx.path("bptt", "bptt_vs_node_perturbation.png"),
    )
    return summary


def rows(r: dict, ctx: Context) -> list[Row]:
    B = r[NAME]
    return [
        Row(
            experiment="BPTT against node perturbation (final mean error)",
            paper="(not in the paper)",
            measured="BPTT "
            + ", ".join(f"{m['mean_error_mm']:.2f}" for m in B["BPTT"])
            + " mm; node perturbation "
            + ", ".join(f"{m['mean_error_mm']:.2f}" for m in B["node perturbation"])
            + " mm",
            setting="BPTT "
            + ", ".join(f"{m['episodes']} ep / {m['wall_time_s']:.0f} s" for m in B["BPTT"]),
            meets=None,
        )
    ]


FIGURES = (
    Figure(
        "bptt/bptt_vs_node_perturbation.png",
        "bptt_vs_node_perturbation.png",
        "BPTT against node perturbation: noise-free loss against episodes and against wall "
        "time, every seed.",
        13.0,
    ),
)
