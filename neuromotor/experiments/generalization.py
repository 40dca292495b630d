"""Rapid generalization (Sec. IV-B, Figs. 8-11): new targets by a search of the latent space.

On the main runs of motion learning: 40 new targets inside the circle after ``iterations`` and
``long_iterations`` CMA-ES iterations (Fig. 8), targets on four smaller circles (Fig. 9, first
seed), inverse-distance against random initialization (Fig. 10), latent spaces of 4 against 8
learned states (Fig. 11, first seed); see ``neuromotor.generalization.experiment``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._context import (
    TARGET_SAMPLE_SEED,
    Context,
    Figure,
    Row,
    check_int,
    pm,
    uniform_in_circle,
    write_targets,
)

NAME = "generalization"
TITLE = "rapid generalization (Figs. 8-11)"
BASES = (("all", "8"), ("A,C,E,G", "4 (A, C, E, G)"), ("B,D,F,H", "4 (B, D, F, H)"))


@dataclass(frozen=True)
class GeneralizationSettings:
    """The searches.

    Attributes:
        new_targets: targets drawn uniformly inside the circle (Figs. 8, 10, 11).
        iterations: CMA-ES iterations of the headline search (the paper's 10).
        long_iterations: CMA-ES iterations of the long searches (50, Fig. 11).
        popsize: CMA-ES candidates per target and iteration (the paper's 10).
        circle_radii_m: radii of the Fig. 9 circles, m.
        targets_per_circle: targets on each Fig. 9 circle.
    """

    new_targets: int = 40
    iterations: int = 10
    long_iterations: int = 50
    popsize: int = 10
    circle_radii_m: tuple[float, ...] = (0.12, 0.10, 0.08, 0.06)
    targets_per_circle: int = 8

    def __post_init__(self) -> None:
        for name in ("new_targets", "iterations", "long_iterations", "targets_per_circle"):
            check_int(name, getattr(self, name), 1)
        check_int("popsize", self.popsize, 2)
        for r in self.circle_radii_m:
            if not 0 < r < 0.14:
                raise ValueError(f"circle radii must be in (0, 0.14) m, got {r!r}")

    @classmethod
    def quick(cls) -> GeneralizationSettings:
        return cls(new_targets=8, iterations=3, long_iterations=6, targets_per_circle=2)


Settings = GeneralizationSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return []


def _search(ctx: Context, folder: str, **kw) -> dict:
    from ..generalization.experiment import RESULTS, generalize

    d = ctx.out / "generalization" / folder
    if (d / RESULTS).exists():
        return json.loads((d / RESULTS).read_text())
    return generalize(out_dir=d, device=ctx.device, **kw)


def run(ctx: Context) -> dict:
    from ..plotting.generalization import plot_loss_per_iteration

    s = ctx.settings.generalization
    inside = write_targets(
        ctx.path("targets", "new_targets_inside.csv"),
        uniform_in_circle(s.new_targets, 0.14, TARGET_SAMPLE_SEED),
        header=("angle_deg", "radius_m"),
    )
    circles = write_targets(
        ctx.path("targets", "fig9_circles.csv"),
        [
            (k * 360.0 / s.targets_per_circle, r)
            for r in s.circle_radii_m
            for k in range(s.targets_per_circle)
        ],
        header=("angle_deg", "radius_m"),
    )

    def search(folder: str, seed: int, targets: Path = inside, **kw) -> dict:
        return _search(
            ctx, folder, checkpoint_dir=ctx.main_run(seed), targets_file=targets, seed=seed,
            popsize=s.popsize, **kw,
        )  # fmt: skip

    res: dict = {"short": {}, "long": {}, "init": {"idw": {}, "random": {}}, "basis": {}}
    long_it, short_it = s.long_iterations, s.iterations
    for seed in ctx.seeds:
        res["short"][seed] = search(f"inside-{short_it}it-seed{seed}", seed, iterations=short_it)
        res["long"][seed] = search(
            f"inside-{long_it}it-seed{seed}", seed, iterations=long_it, figures=False
        )
        res["init"]["idw"][seed] = res["short"][seed]
        res["init"]["random"][seed] = search(
            f"inside-random-seed{seed}", seed, iterations=short_it, init="random", figures=False
        )
    first = ctx.seeds[0]
    fig9 = search(f"circles-seed{first}", first, circles, iterations=short_it)
    for basis, _ in BASES:
        res["basis"][basis] = search(
            f"basis-{basis.replace(',', '')}-seed{first}", first, iterations=long_it,
            init="mean", basis=basis, figures=False,
        )  # fmt: skip

    def errs(d):
        return np.array([[t["final_error_mm"] for t in r["targets"]] for r in d.values()])

    short, long_ = errs(res["short"]), errs(res["long"])
    curves = {
        k: [np.asarray(r["mean_best_loss_per_iteration"]) for r in v.values()]
        for k, v in res["init"].items()
    }
    plot_loss_per_iteration(
        {"inverse-distance (idw)": curves["idw"], "random": curves["random"]},
        ctx.path("generalization", "fig10_idw_vs_random.png"),
        title=f"{s.new_targets} new targets, {len(ctx.seeds)} seeds",
    )
    labels = {"all": "8 learned states", "A,C,E,G": "4 states: A, C, E, G"}
    labels["B,D,F,H"] = "4 states: B, D, F, H"
    basis_curves = {
        labels[b]: [np.asarray(r["mean_best_loss_per_iteration"])] for b, r in res["basis"].items()
    }
    plot_loss_per_iteration(
        basis_curves,
        ctx.path("generalization", "fig11_latent_bases.png"),
        title=f"{s.new_targets} new targets, mean initialization, seed {first}",
    )
    k5 = min(5, s.iterations)
    idw5 = np.exp(np.mean(np.log(np.asarray(curves["idw"]))[:, :k5], axis=0))
    rnd5 = np.exp(np.mean(np.log(np.asarray(curves["random"]))[:, :k5], axis=0))
    return {
        "n_targets": s.new_targets,
        "target_sample_seed": TARGET_SAMPLE_SEED,
        "iterations": s.iterations,
        "long_iterations": s.long_iterations,
        "popsize": s.popsize,
        "short_mean_error_mm": float(short.mean()),
        "short_std_error_mm": float(short.std()),
        "short_mean_error_mm_per_seed": short.mean(1).tolist(),
        "long_mean_error_mm": float(long_.mean()),
        "long_std_error_mm": float(long_.std()),
        "long_mean_error_mm_per_seed": long_.mean(1).tolist(),
        "search_wall_time_s": [r["wall_time_s"] for r in res["short"].values()],
        "rollouts": [r["rollouts"] for r in res["short"].values()],
        "explained_variance": [r["latent"]["explained_variance"] for r in res["short"].values()],
        "relative_reconstruction_error": [
            float(np.mean(r["latent"]["relative_reconstruction_error"]))
            for r in res["short"].values()
        ],
        "reconstructed_error_mm": [
            float(np.mean(r["latent"]["reconstructed_error_mm"])) for r in res["short"].values()
        ],
        "idw_geometric_mean_loss_first_iterations": idw5.tolist(),
        "random_geometric_mean_loss_first_iterations": rnd5.tolist(),
        "idw_faster": bool(np.all(idw5 < rnd5)),
        "basis_mean_error_mm": {b: r["mean_error_mm"] for b, r in res["basis"].items()},
        "circles_mean_error_mm": fig9["mean_error_mm"],
    }


def rows(r: dict, ctx: Context) -> list[Row]:
    G = r[NAME]
    seeds = ", ".join(map(str, ctx.seeds))
    out = [
        Row(
            experiment=f"Rapid generalization, {G['n_targets']} new targets, "
            f"{G['iterations']} iterations (Fig. 8)",
            paper="0.75 +- 0.67 mm",
            measured=pm(G["short_mean_error_mm"], G["short_std_error_mm"])
            + " (per seed "
            + ", ".join(f"{e:.2f}" for e in G["short_mean_error_mm_per_seed"])
            + ")",
            setting=f"training seeds {seeds}; lambda {G['popsize']}; search "
            + ", ".join(f"{t:.1f} s" for t in G["search_wall_time_s"]),
            meets=all(e <= 0.75 for e in G["short_mean_error_mm_per_seed"]),
        ),
        Row(
            experiment=f"Rapid generalization after {G['long_iterations']} iterations",
            paper="(below 1 mm, Fig. 11)",
            measured=pm(G["long_mean_error_mm"], G["long_std_error_mm"])
            + " (per seed "
            + ", ".join(f"{e:.2f}" for e in G["long_mean_error_mm_per_seed"])
            + ")",
            setting=f"training seeds {seeds}",
            meets=all(e < 1.0 for e in G["long_mean_error_mm_per_seed"]),
        ),
    ]
    for basis, label in BASES:
        e = G["basis_mean_error_mm"][basis]
        out.append(
            Row(
                experiment=f"Latent space of {label} learned states, {G['long_iterations']} "
                "iterations (Fig. 11)",
                paper="below 1 mm",
                measured=f"{e:.2f} mm",
                setting=f"training seed {ctx.seeds[0]} only; mean initialization",
                meets=e < 1.0,
            )
        )
    out.append(
        Row(
            experiment="Inverse-distance faster than random initialization (Fig. 10)",
            paper="idw lower loss in the first iterations",
            measured="geometric-mean best loss, iterations 1-5: idw "
            + "/".join(f"{v:.1e}" for v in G["idw_geometric_mean_loss_first_iterations"])
            + ", random "
            + "/".join(f"{v:.1e}" for v in G["random_geometric_mean_loss_first_iterations"])
            + " m^2",
            setting=f"training and search seeds {seeds}",
            meets=G["idw_faster"],
        )
    )
    return out


FIGURES = (
    Figure(
        "generalization/inside-{it}it-seed{s}/fig8_trajectories.png",
        "fig8_new_targets_seed{s}.png",
        "Fig. 8: reaches to the 40 new targets after the short search.",
        8.0,
    ),
    Figure(
        "generalization/circles-seed{s}/fig9_latent.png",
        "fig9_latent_coordinates.png",
        "Fig. 9: the optimal latent coordinates of targets on four smaller circles, beside the "
        "learned ones.",
        9.0,
    ),
    Figure(
        "generalization/fig10_idw_vs_random.png",
        "fig10_idw_vs_random.png",
        "Fig. 10: best loss per iteration from the inverse-distance start and from random starts.",
        10.0,
    ),
    Figure(
        "generalization/fig11_latent_bases.png",
        "fig11_latent_bases.png",
        "Fig. 11: best loss per iteration in latent spaces of 8 and of 4 learned states.",
        11.0,
    ),
)
