"""BPTT against node perturbation (not in the paper): the same network trained by gradients.

For each seed, ``bptt/seed{s}`` trains the preparation network by backpropagation through the
plant with the tuned default (``TrainingConfig.make("bptt")``, the budget of the settings); its
curves are set beside the main node-perturbation runs of motion learning, against episodes and
against wall time, and ``summarize`` measures both methods the same way: final error, the first
noise-free evaluation at or below 1 mm (episode and wall time), updates, time per episode and
peak memory. ``scripts/learner_comparison.py`` runs the same comparison on five seeds with the
default budgets of both methods.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ._context import Context, Figure, Row, check_int

NAME = "bptt"
TITLE = "BPTT against node perturbation"

METHODS = ("node perturbation", "BPTT")
"""Labels of the two learners in summaries, tables and figures."""


@dataclass(frozen=True)
class LearnerComparisonSettings:
    """The BPTT runs of the reproduction.

    Attributes:
        episodes: budget of each BPTT run, episodes (the default of ``TrainingConfig.make("bptt")``
            is 16 000; the reproduction spends less, see docs/experiments/motion_learning.md).
        eval_every: episodes between the noise-free evaluations of each BPTT run.
    """

    episodes: int = 8_000
    eval_every: int = 80

    def __post_init__(self) -> None:
        check_int("episodes", self.episodes, 1)
        check_int("eval_every", self.eval_every, 1)

    @classmethod
    def quick(cls) -> LearnerComparisonSettings:
        return cls(episodes=48, eval_every=16)


def config(ctx: Context, seed: int):
    from ..training import TrainingConfig

    s = ctx.settings.bptt
    return TrainingConfig.make(
        "bptt",
        seed=seed,
        episodes=s.episodes,
        eval_every=s.eval_every,
        floor_iterations=0,
        compile_plant=ctx.settings.compile_plant,
    )


Settings = LearnerComparisonSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return [(f"bptt/seed{seed}", config(ctx, seed)) for seed in ctx.seeds]


# ---------------------------------------------------------------------------- measures
def first_below(metrics: Mapping, level_mm: float = 1.0) -> dict | None:
    """The first noise-free evaluation at or below ``level_mm``: episode and times, or None.

    Read from the evaluation curve, so that runs written before the first crossings carried
    their wall times give the same answer.
    """
    for e in metrics["eval_curve"]:
        if e["mean_error_mm"] <= level_mm:
            return {
                "episode": e["episode"],
                "wall_time_s": e["wall_time_s"],
                "train_time_s": e["train_time_s"],
            }
    return None


def run_measures(metrics: Mapping) -> dict:
    """The comparison's measures of one run (``metrics.json``)."""
    first = first_below(metrics)
    eval_every = metrics["config"]["eval_every"]
    memory = metrics.get("memory") or {}
    return {
        "seed": metrics["seed"],
        "final_error_mm": metrics["mean_error_mm"],
        "best_error_mm": min(e["mean_error_mm"] for e in metrics["eval_curve"]),
        "first_1mm_episode": None if first is None else first["episode"],
        "first_1mm_wall_time_s": None if first is None else first["wall_time_s"],
        "first_1mm_train_time_s": None if first is None else first["train_time_s"],
        # the first crossing is known to within one evaluation interval
        "first_1mm_resolution": None if first is None else eval_every / max(first["episode"], 1),
        "episodes": metrics["episodes"],
        "updates": metrics["updates"],
        "wall_time_s": metrics["wall_time_s"],
        "train_time_s": metrics["train_time_s"],
        "ms_per_episode": 1e3 * metrics["train_time_s"] / metrics["episodes"],
        "peak_rss_mib": memory.get("peak_rss_mib"),
        "rss_at_start_mib": memory.get("rss_at_start_mib"),
        "divergence_resets": len(metrics.get("divergence_resets", [])),
        "machine": metrics.get("machine"),
    }


def _median(values: Sequence) -> float | None:
    """The median, with None (a seed that never got there) counted as larger than any value.

    Such values are censored, not missing: the median is still known while fewer than half of
    the seeds lack a value, and None once the middle value itself is one of them.
    """
    if not values:
        return None
    v = np.array([np.inf if x is None else float(x) for x in values])
    m = float(np.median(v))
    return None if not np.isfinite(m) else m


def summarize(runs: Mapping[str, Sequence[Mapping]]) -> dict:
    """Per-run measures and medians of each method, and the ratios BPTT / node perturbation.

    Args:
        runs: method label (``METHODS``) -> the ``metrics.json`` dicts of its seeds.

    Returns:
        ``{"runs": {label: [measures]}, "median": {label: {...}}, "ratio": {...}}``; a seed
        that never reached 1 mm counts as later than any that did (`_median`), so a median is
        None only when half of the seeds or more never got there.
    """
    per = {label: [run_measures(m) for m in ms] for label, ms in runs.items()}
    keys = ("final_error_mm", "first_1mm_episode", "first_1mm_wall_time_s", "ms_per_episode")
    med = {label: {k: _median([r[k] for r in rs]) for k in keys} for label, rs in per.items()}
    ratio = {}
    if set(METHODS) <= set(med):
        b, n = med["BPTT"], med["node perturbation"]
        for k in ("first_1mm_episode", "first_1mm_wall_time_s"):
            ratio[k] = None if b[k] is None or n[k] is None else b[k] / n[k]
    return {"runs": per, "median": med, "ratio": ratio}


def _fmt(v, spec: str, none: str = "-") -> str:
    return none if v is None else format(v, spec)


def _seconds(v) -> str:
    return "-" if v is None else f"{v:.0f} s"


def table_markdown(summary: Mapping) -> str:
    """The comparison table (one line per method and seed, then the medians) as markdown."""
    lines = [
        "| method | seed | final error | first at or below 1 mm | wall time to 1 mm | updates | "
        "time per episode | peak memory |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, rs in summary["runs"].items():
        for r in rs:
            mem = "-" if r["peak_rss_mib"] is None else f"{r['peak_rss_mib']:.0f} MiB"
            lines.append(
                f"| {label} | {r['seed']} | {r['final_error_mm']:.2f} mm | "
                f"{_fmt(r['first_1mm_episode'], ',d', 'not reached')} | "
                f"{_seconds(r['first_1mm_wall_time_s'])} | {r['updates']:,} | "
                f"{r['ms_per_episode']:.2f} ms | {mem} |"
            )
    for label, m in summary["median"].items():
        lines.append(
            f"| {label} | median | {m['final_error_mm']:.2f} mm | "
            f"{_fmt(m['first_1mm_episode'], ',.0f')} | "
            f"{_seconds(m['first_1mm_wall_time_s'])} | | {m['ms_per_episode']:.2f} ms | |"
        )
    return "\n".join(lines).replace(",", "\u2009")


def error_curves(metrics: Mapping, x_key: str) -> np.ndarray:
    """(E, 2) ``[x, mean error mm]`` of a run's noise-free evaluations (x: episode or time)."""
    return np.array([[e[x_key], e["mean_error_mm"]] for e in metrics["eval_curve"]], dtype=float)


# ---------------------------------------------------------------------------- the step
def run(ctx: Context) -> dict:
    from ..plotting.learning import plot_learner_bands

    runs = {"node perturbation": [], "BPTT": []}
    for seed in ctx.seeds:
        runs["BPTT"].append(ctx.train(f"bptt/seed{seed}", config(ctx, seed)))
        main = ctx.main_run(seed) / "metrics.json"
        runs["node perturbation"].append(json.loads(main.read_text()))
    plot_learner_bands(
        {k: [error_curves(m, "episode") for m in v] for k, v in runs.items()},
        {k: [error_curves(m, "wall_time_s") for m in v] for k, v in runs.items()},
        ctx.path("bptt", "bptt_vs_node_perturbation.png"),
    )
    return summarize(runs)


def rows(r: dict, ctx: Context) -> list[Row]:
    S = r[NAME]
    b, n = S["runs"]["BPTT"], S["runs"]["node perturbation"]
    mb, mn = S["median"]["BPTT"], S["median"]["node perturbation"]

    def firsts(rs):
        return ", ".join(_fmt(x["first_1mm_episode"], "d") for x in rs)

    ratio = S["ratio"].get("first_1mm_episode")
    return [
        Row(
            experiment="BPTT against node perturbation (final mean error; first episode at or "
            "below 1 mm)",
            paper="(not in the paper)",
            measured="BPTT "
            + ", ".join(f"{x['final_error_mm']:.2f}" for x in b)
            + f" mm (1 mm at {firsts(b)}); node perturbation "
            + ", ".join(f"{x['final_error_mm']:.2f}" for x in n)
            + f" mm (1 mm at {firsts(n)})"
            + ("" if ratio is None else f"; median episodes ratio {ratio:.3f}"),
            setting=f"BPTT {b[0]['episodes']} episodes, {mb['ms_per_episode']:.1f} ms/episode; "
            f"node perturbation {mn['ms_per_episode']:.2f} ms/episode; wall time to 1 mm "
            f"(median) BPTT {_fmt(mb['first_1mm_wall_time_s'], '.0f')} s, node perturbation "
            f"{_fmt(mn['first_1mm_wall_time_s'], '.0f')} s",
            meets=None,
        )
    ]


FIGURES = (
    Figure(
        "bptt/bptt_vs_node_perturbation.png",
        "bptt_vs_node_perturbation.png",
        "BPTT against node perturbation: noise-free mean error over A-H against episodes and "
        "against wall time, median and range over the seeds.",
        13.0,
    ),
)
