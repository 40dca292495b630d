"""Human-like reaches (not in the paper): trajectory costs, measured before and after learning.

The paper names the lack of trajectory constraints as a limitation (Sec. V); this experiment
measures it and what the trajectory costs of ``neuromotor.trajectory`` change:

1. the reach measures (``analysis.reach``) of the main runs of motion learning (eq. (32) alone)
   on A-H, every seed, and of their generalized reaches to the 40 new targets (Fig. 8);
2. the execution network's floor under the human-like task: ``x_e(0)`` optimized per target
   directly (``analysis.trajectory_floor``), before any training, for ``floor_seeds``;
3. ``neuromotor train --task human-like`` for ``seeds`` (``human/np-human-seed{s}``);
4. rapid generalization from those runs to the same 40 new targets, searching with the same
   cost (``generalization.generalize``);
5. figures: the reaches of Figs. 4 and 8 without and with the costs side by side, the speed
   profiles with their minimum-jerk profiles, and ``human/measures.md``, a table of the measures.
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
    uniform_in_circle,
    write_targets,
)

NAME = "human_like"
TITLE = "human-like reaches (trajectory costs)"

GOALS = {
    "mean_linearity": 0.10,
    "mean_speed_profile_r2": 0.90,
    "single_peak": 8,
    "mean_error_mm": 1.0,
    "mean_final_speed_mps": 0.02,
    "train_minutes": 15.0,
    "new_linearity": 0.15,
    "new_r2": 0.85,
    "new_error_mm": 1.0,
}
"""The project's marks for human-like reaches (the paper gives none)."""


@dataclass(frozen=True)
class HumanLikeSettings:
    """What the human-like step runs.

    Attributes:
        seeds: training seeds of the human-like runs (each about 15 min on one thread), among
            the reproduction's seeds (None: its first seed); the measures of the eq. (32) runs
            use every seed of the reproduction.
        episodes: budget of each human-like run (None: the preset's).
        eval_every: episodes between its noise-free evaluations (None: the preset's).
        floor_seeds: seeds whose execution network's floor under the human-like task is
            measured before training (None: the first seed of the reproduction).
        floor_iterations: Levenberg-Marquardt iterations of that floor (0: skip it).
        new_targets: targets drawn inside the circle, as for Fig. 8.
        iterations: CMA-ES iterations of the generalization search.
        popsize: CMA-ES candidates per target and iteration.
    """

    seeds: tuple[int, ...] | None = None
    episodes: int | None = None
    eval_every: int | None = None
    floor_seeds: tuple[int, ...] | None = None
    floor_iterations: int = 30
    new_targets: int = 40
    iterations: int = 10
    popsize: int = 10

    def __post_init__(self) -> None:
        for s in (*(self.seeds or ()), *(self.floor_seeds or ())):
            check_int("seed", s, 0)
        for name in ("episodes", "eval_every"):
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), 1)
        check_int("floor_iterations", self.floor_iterations, 0)
        check_int("new_targets", self.new_targets, 1)
        check_int("iterations", self.iterations, 1)
        check_int("popsize", self.popsize, 2)

    @classmethod
    def quick(cls) -> HumanLikeSettings:
        return cls(
            episodes=1_040, eval_every=520, floor_iterations=1, new_targets=4, iterations=2,
            popsize=4,
        )  # fmt: skip


Settings = HumanLikeSettings
"""This experiment's settings (the name every experiment module exports)."""


def config(ctx: Context, seed: int):
    """The ``TrainingConfig`` of the human-like run of ``seed`` (``train --task human-like``)."""
    from ..training import TrainingConfig

    s = ctx.settings.human_like
    changes = {k: getattr(s, k) for k in ("episodes", "eval_every") if getattr(s, k) is not None}
    return TrainingConfig.human_like(seed=seed, compile_plant=ctx.settings.compile_plant, **changes)


def folder(seed: int) -> str:
    return f"human/np-human-seed{seed}"


def seeds(ctx: Context, floor: bool = False) -> tuple[int, ...]:
    """The human-like training seeds (or the floor's), checked against the reproduction's."""
    s = ctx.settings.human_like
    chosen = (s.floor_seeds if floor else s.seeds) or ctx.seeds[:1]
    if not floor and not set(chosen) <= set(ctx.seeds):
        raise ValueError(
            f"human_like.seeds {list(chosen)} must be among the reproduction's seeds "
            f"{list(ctx.seeds)} (their eq. (32) runs are the comparison)"
        )
    return tuple(chosen)


def jobs(ctx: Context) -> list:
    return [(folder(seed), config(ctx, seed)) for seed in seeds(ctx)]


def _measure_run(run_dir: Path) -> dict:
    from ..training import load_trained, noise_free_evaluation, reach_evaluation

    _, setup, _ = load_trained(run_dir)
    ev = noise_free_evaluation(setup)
    keep = ("final_error_mm", "mean_error_mm", "final_speed_mps")
    return {**reach_evaluation(setup), **{k: ev[k] for k in keep}}


def _floor(ctx: Context, seed: int) -> dict:
    from ..analysis.trajectory_floor import TrajectoryLM, trajectory_floor
    from ..training import build

    p = ctx.path("human", f"floor-seed{seed}.json")
    if p.exists():
        return json.loads(p.read_text())
    ctx.log(f"  human-like floor, seed {seed}")
    cfg = config(ctx, seed)
    import dataclasses

    setup = build(dataclasses.replace(cfg, compile_plant=False), ctx.device)
    it = ctx.settings.human_like.floor_iterations
    r = trajectory_floor(setup.reacher, setup.targets, TrajectoryLM(iterations=it))
    r["seed"] = seed
    r.pop("x0")
    p.write_text(json.dumps(r, indent=1))
    return r


def _search(ctx: Context, name: str, checkpoint: Path, targets: Path, seed: int) -> dict:
    from ..generalization.experiment import RESULTS, generalize

    s = ctx.settings.human_like
    d = ctx.out / "human" / name
    if (d / RESULTS).exists():
        return json.loads((d / RESULTS).read_text())
    # CMA-ES scores candidates by the task's whole loss (the gradient search fits eq. (32)'s
    # four residuals only), from the library's first guess in the plane
    return generalize(checkpoint, targets, d, method="cmaes", init="library", latent_dim=2,
                      iterations=s.iterations, popsize=s.popsize, seed=seed,
                      device=ctx.device)  # fmt: skip


def _keys(r: dict) -> dict:
    keep = ("mean_linearity", "mean_speed_profile_r2", "linearity", "speed_profile_r2",
            "speed_peaks", "final_error_mm", "final_speed_mps", "mean_error_mm")  # fmt: skip
    out = {k: r[k] for k in keep if k in r}
    if "final_error_mm" not in out:  # generalize keeps the errors per target
        out["final_error_mm"] = [t["final_error_mm"] for t in r["targets"]]
    out["single_peak"] = int(sum(1 for p in r["speed_peaks"] if p == 1))
    out["mean_final_speed_mps"] = float(np.mean(r["final_speed_mps"]))
    out["mean_error_mm"] = float(np.mean(out["final_error_mm"]))
    return out


def run(ctx: Context) -> dict:
    s = ctx.settings.human_like
    targets = write_targets(
        ctx.path("human", "new_targets_inside.csv"),
        uniform_in_circle(s.new_targets, 0.14, TARGET_SAMPLE_SEED),
        header=("angle_deg", "radius_m"),
    )
    paper = {seed: _keys(_measure_run(ctx.main_run(seed))) for seed in ctx.seeds}
    paper_new = {
        seed: _keys(_search(ctx, f"paper-inside-seed{seed}", ctx.main_run(seed), targets, seed))
        for seed in seeds(ctx)
    }
    floor_seeds = seeds(ctx, floor=True) if s.floor_iterations else ()
    floors = {seed: _floor(ctx, seed) for seed in floor_seeds}
    runs = {seed: ctx.train(f, c) for seed, (f, c) in zip(seeds(ctx), jobs(ctx), strict=True)}
    human = {seed: _keys(runs[seed]) for seed in seeds(ctx)}
    for seed in seeds(ctx):
        human[seed]["train_time_min"] = runs[seed]["wall_time_s"] / 60.0
        human[seed]["episodes"] = runs[seed]["episodes"]
    human_new = {
        seed: _keys(_search(ctx, f"human-inside-seed{seed}", ctx.out / folder(seed), targets, seed))
        for seed in seeds(ctx)
    }
    _figures(ctx, seeds(ctx))
    out = {
        "paper": paper,
        "paper_new_targets": paper_new,
        "floor": {
            seed: {
                "summary": f["summary"],
                "mean_error_mm": f["mean_error_mm"],
                "wall_time_s": f["wall_time_s"],
                "iterations": f["iterations"],
            }  # fmt: skip
            for seed, f in floors.items()
        },
        "human": human,
        "human_new_targets": human_new,
        "goals": GOALS,
    }
    ctx.path("human", "measures.md").write_text(measures_table(out))
    return out


def _figures(ctx: Context, seeds) -> None:
    import torch

    from ..plotting.learning import recorded_reaches
    from ..plotting.reach import plot_reaches_side_by_side, plot_speed_profiles
    from ..training import load_trained

    for seed in seeds:
        reaches = {}
        for label, d in (("eq. (32) alone", ctx.main_run(seed)),
                         ("with trajectory costs", ctx.out / folder(seed))):  # fmt: skip
            _, setup, _ = load_trained(d)
            reaches[label] = recorded_reaches(setup)[1].trajectory
        start = setup.task.start_hand(dtype=torch.float64).numpy()
        names = setup.task.target_names
        tgt = setup.targets.double().numpy()
        plot_reaches_side_by_side(
            {k: t.hand_position_m.double().numpy() for k, t in reaches.items()}, tgt, start,
            names, ctx.path("human", f"fig4_human_like_seed{seed}.png"),
            title=f"reaches to A-H, seed {seed}",
        )  # fmt: skip
        plot_speed_profiles(
            next(iter(reaches.values())).time_s.double().numpy(),
            {k: t.hand_velocity_mps.double().norm(dim=-1).numpy() for k, t in reaches.items()},
            names, ctx.path("human", f"speed_profiles_seed{seed}.png"),
            title=f"hand speed, seed {seed} (dashed: minimum-jerk profile of each reach)",
        )  # fmt: skip
        new = {}
        for label, name in (("eq. (32) alone", "paper"), ("with trajectory costs", "human")):
            r = torch.load(ctx.out / "human" / f"{name}-inside-seed{seed}" / "reaches.pt")
            new[label] = r["hand_position_m"].double().numpy()
            new_targets = r["targets_m"].double().numpy()
        plot_reaches_side_by_side(
            new, new_targets, start, [""] * len(new_targets),
            ctx.path("human", f"fig8_human_like_seed{seed}.png"),
            title=f"{len(new_targets)} new targets after the search, seed {seed}",
        )  # fmt: skip


def measures_table(r: dict) -> str:
    """The measures as a markdown table: eq. (32) alone against the trajectory costs."""

    def fmt(d: dict, key: str, f: str) -> str:
        vals = [v[key] for v in d.values() if key in v]
        if not vals:
            return "-"
        per = ", ".join(format(v, f) for v in vals)
        mean = format(float(np.mean(vals)), ".1f" if f == "d" else f)
        return f"{mean} ({per})" if len(vals) > 1 else per

    lines = [
        "| measure | eq. (32) alone | with trajectory costs | goal |",
        "|---|---|---|---|",
        f"| linearity, mean over A-H | {fmt(r['paper'], 'mean_linearity', '.3f')} | "
        f"{fmt(r['human'], 'mean_linearity', '.3f')} | <= 0.10 |",
        f"| speed-profile R^2, mean over A-H | {fmt(r['paper'], 'mean_speed_profile_r2', '.2f')} | "
        f"{fmt(r['human'], 'mean_speed_profile_r2', '.2f')} | >= 0.90 |",
        f"| reaches with one speed peak (of 8) | {fmt(r['paper'], 'single_peak', 'd')} | "
        f"{fmt(r['human'], 'single_peak', 'd')} | 8 |",
        f"| final error, mean over A-H (mm) | {fmt(r['paper'], 'mean_error_mm', '.2f')} | "
        f"{fmt(r['human'], 'mean_error_mm', '.2f')} | <= 1.0 |",
        f"| final speed, mean over A-H (m/s) | {fmt(r['paper'], 'mean_final_speed_mps', '.3f')} | "
        f"{fmt(r['human'], 'mean_final_speed_mps', '.3f')} | <= 0.02 |",
        f"| training time (min, one thread) | - | {fmt(r['human'], 'train_time_min', '.1f')} | "
        "<= 15 |",
    ]
    for key, f, label, goal in (
        ("mean_linearity", ".3f", "linearity", "<= 0.15"),
        ("mean_speed_profile_r2", ".2f", "speed-profile R^2", ">= 0.85"),
        ("mean_error_mm", ".2f", "final error (mm)", "<= 1.0"),
    ):
        lines.append(
            f"| new targets after the search: {label} | {fmt(r['paper_new_targets'], key, f)} | "
            f"{fmt(r['human_new_targets'], key, f)} | {goal} |"
        )
    for seed, fl in r["floor"].items():
        s = fl["summary"]
        lines.append(
            f"| floor of the human-like task, seed {seed}: linearity / R^2 / single peaks / error"
            f" | - | {s['mean_linearity']:.3f} / {s['mean_speed_profile_r2']:.2f} / "
            f"{s['single_peak_reaches']} / {s['mean_final_error_mm']:.2f} mm | - |"
        )
    return "\n".join(lines) + "\n"


def rows(r: dict, ctx: Context) -> list[Row]:
    H = r[NAME]
    g = GOALS
    seeds = ", ".join(map(str, H["human"]))
    paper_seeds = ", ".join(map(str, H["paper"]))

    def per(d, key, f):
        return ", ".join(format(v[key], f) for v in d.values())

    out = [
        Row(
            "Human-like reaches, A-H: linearity / speed-profile R^2 / single peaks (eq. 32 alone)",
            "(not in the paper; Sec. V names the limitation)",
            f"{per(H['paper'], 'mean_linearity', '.3f')} / "
            f"{per(H['paper'], 'mean_speed_profile_r2', '.2f')} / "
            f"{per(H['paper'], 'single_peak', 'd')} of 8",
            f"main runs, seeds {paper_seeds}",
            None,
        ),
        Row(
            "Human-like reaches, A-H, with trajectory costs: linearity / R^2 / single peaks / "
            "error / final speed",
            f"goals <= {g['mean_linearity']} / >= {g['mean_speed_profile_r2']} / 8 of 8 / "
            f"<= {g['mean_error_mm']} mm / <= {g['mean_final_speed_mps']} m/s",
            f"{per(H['human'], 'mean_linearity', '.3f')} / "
            f"{per(H['human'], 'mean_speed_profile_r2', '.2f')} / "
            f"{per(H['human'], 'single_peak', 'd')} / {per(H['human'], 'mean_error_mm', '.2f')} mm"
            f" / {per(H['human'], 'mean_final_speed_mps', '.3f')} m/s",
            f"train --task human-like, seeds {seeds}; "
            f"{per(H['human'], 'train_time_min', '.1f')} min",
            all(
                v["mean_linearity"] <= g["mean_linearity"]
                and v["mean_speed_profile_r2"] >= g["mean_speed_profile_r2"]
                and v["single_peak"] == g["single_peak"]
                and v["mean_error_mm"] <= g["mean_error_mm"]
                and v["mean_final_speed_mps"] <= g["mean_final_speed_mps"]
                and v["train_time_min"] <= g["train_minutes"]
                for v in H["human"].values()
            ),
        ),
        Row(
            "Human-like reaches, new targets after the search: linearity / R^2 / error",
            f"goals <= {g['new_linearity']} / >= {g['new_r2']} / <= {g['new_error_mm']} mm",
            f"{per(H['human_new_targets'], 'mean_linearity', '.3f')} / "
            f"{per(H['human_new_targets'], 'mean_speed_profile_r2', '.2f')} / "
            f"{per(H['human_new_targets'], 'mean_error_mm', '.2f')} mm (eq. 32 alone: "
            f"{per(H['paper_new_targets'], 'mean_linearity', '.3f')} / "
            f"{per(H['paper_new_targets'], 'mean_speed_profile_r2', '.2f')} / "
            f"{per(H['paper_new_targets'], 'mean_error_mm', '.2f')} mm)",
            f"seeds {seeds}; the search minimizes the same cost",
            all(
                v["mean_linearity"] <= g["new_linearity"]
                and v["mean_speed_profile_r2"] >= g["new_r2"]
                and v["mean_error_mm"] <= g["new_error_mm"]
                for v in H["human_new_targets"].values()
            ),
        ),
    ]
    for seed, fl in H["floor"].items():
        s = fl["summary"]
        out.append(
            Row(
                "Floor of the human-like task (x_e(0) optimized, before training)",
                "(not in the paper)",
                f"linearity {s['mean_linearity']:.3f}, R^2 {s['mean_speed_profile_r2']:.2f}, "
                f"{s['single_peak_reaches']} of 8 single-peaked, {s['mean_final_error_mm']:.2f} mm",
                f"seed {seed}, {fl['iterations']} Levenberg-Marquardt iterations, "
                f"{fl['wall_time_s']:.0f} s",
                None,
            )
        )
    return out


FIGURES = (
    Figure(
        "human/fig4_human_like_seed{s}.png",
        "fig4_human_like_seed{s}.png",
        "Reaches to A-H learned with eq. (32) alone and with the trajectory costs, side by side.",
        4.5,
    ),
    Figure(
        "human/speed_profiles_seed{s}.png",
        "speed_profiles_human_like_seed{s}.png",
        "Hand speed of the reaches to A-H, with the minimum-jerk profile of each reach dashed.",
        4.6,
    ),
    Figure(
        "human/fig8_human_like_seed{s}.png",
        "fig8_human_like_seed{s}.png",
        "Reaches to the 40 new targets after the search, with eq. (32) alone and with the "
        "trajectory costs.",
        8.5,
    ),
)
