"""One RNN against two (Sec. IV-A-4, Fig. 7): the same rule and budget for both networks.

For each seed, ``compare/two-rnn-seed{s}`` and ``compare/one-rnn-seed{s}`` train with the default
node-perturbation rule for ``episodes`` episodes (smaller than the main runs' budget: the full
budget for both networks and every seed would double the reproduction's time). The verdict
compares the mean loss (geometric mean over seeds) at 25, 50 and 100% of the budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._context import Context, Figure, Row, check_int, curve_at

NAME = "compare"
TITLE = "one RNN against two (Fig. 7)"
NETWORKS = (("two RNNs", "two-rnn"), ("one RNN", "one-rnn"))
FRACTIONS = (0.25, 0.5, 1.0)


@dataclass(frozen=True)
class NetworkComparisonSettings:
    """Fig. 7's runs.

    Attributes:
        episodes: budget of each run, episodes.
    """

    episodes: int = 40_000

    def __post_init__(self) -> None:
        check_int("episodes", self.episodes, 1)

    @classmethod
    def quick(cls) -> NetworkComparisonSettings:
        return cls(episodes=2_640)


def config(ctx: Context, seed: int, network: str):
    from ..training import TrainingConfig

    E = ctx.settings.compare.episodes
    return TrainingConfig.make(
        "node-perturbation",
        network,
        seed=seed,
        episodes=E,
        eval_every=max(1, E // 20),
        floor_iterations=0,
        compile_plant=ctx.settings.compile_plant,
    )


Settings = NetworkComparisonSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return [
        (f"compare/{network}-seed{seed}", config(ctx, seed, network))
        for seed in ctx.seeds
        for _, network in NETWORKS
    ]


def run(ctx: Context) -> dict:
    from ..plotting.learning import plot_loss_comparison

    E = ctx.settings.compare.episodes
    curves = {label: [] for label, _ in NETWORKS}
    at = {label: [] for label, _ in NETWORKS}
    errors = {label: [] for label, _ in NETWORKS}
    for seed in ctx.seeds:
        for label, network in NETWORKS:
            m = ctx.train(f"compare/{network}-seed{seed}", config(ctx, seed, network))
            curves[label].append(np.asarray(m["loss_curve"], dtype=float))
            at[label].append([curve_at(m["loss_curve"], f * m["episodes"]) for f in FRACTIONS])
            errors[label].append(m["mean_error_mm"])
    plot_loss_comparison(
        curves,
        ctx.path("compare", "fig7_one_vs_two_rnn.png"),
        title=f"node perturbation, {E} episodes per run",
    )
    geo = {k: np.exp(np.mean(np.log(np.asarray(v)), axis=0)).tolist() for k, v in at.items()}
    return {
        "episodes": E,
        "fractions": list(FRACTIONS),
        "geometric_mean_loss_at_fraction": geo,
        "loss_at_fraction_per_seed": at,
        "final_mean_error_mm": errors,
        "two_faster": bool(
            all(a < b for a, b in zip(geo["two RNNs"], geo["one RNN"], strict=True))
        ),
        "two_faster_every_seed": bool(
            all(
                all(a < b for a, b in zip(t, o, strict=True))
                for t, o in zip(at["two RNNs"], at["one RNN"], strict=True)
            )
        ),
    }


def rows(r: dict, ctx: Context) -> list[Row]:
    C = r[NAME]
    geo = C["geometric_mean_loss_at_fraction"]
    return [
        Row(
            experiment="Two RNNs learn faster than one (Fig. 7)",
            paper="two RNNs faster, lower final error",
            measured="geometric-mean loss at 25/50/100% of the budget: two "
            + "/".join(f"{v:.2e}" for v in geo["two RNNs"])
            + ", one "
            + "/".join(f"{v:.2e}" for v in geo["one RNN"])
            + " m^2",
            setting=f"seeds {', '.join(map(str, ctx.seeds))}; {C['episodes']} episodes per run",
            meets=C["two_faster_every_seed"],
        )
    ]


FIGURES = (
    Figure(
        "compare/fig7_one_vs_two_rnn.png",
        "fig7_one_vs_two_rnn.png",
        "Fig. 7: noise-free loss against episodes for one RNN and for two, the same rule and "
        "budget, every seed.",
        7.0,
    ),
    Figure(
        "compare/one-rnn-seed{s}/fig4_learning.png",
        "fig7b_one_rnn_reaches_seed{s}.png",
        "Fig. 7 (b): the one-RNN network's loss curves and final reaches.",
        7.1,
    ),
)
