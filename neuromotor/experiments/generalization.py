"""Rapid generalization (Sec. IV-B, Figs. 8-11): new targets from the learned states' latent space.

On the main run of every seed, two sets of new targets drawn uniformly inside the circle (the 40
of Figs. 8-11, seed 2022, on which the defaults were chosen, and 40 held-out ones drawn with
``heldout_target_seed``):

- the paper's pipeline (eqs. 22-23 over the learned states, CMA-ES, rho = 2) in the whole plane
  and in the learned coordinates' box, 10 iterations (Fig. 8), and from random starts (Fig. 10);
- the defaults (`SearchSettings()`: an initial-state library and the gradient search);
- the library start with CMA-ES at rho = 2, the gradient search at rho = 2 for
  ``plane_iterations``, and the plane's own optimum (the best of those per target);
- the zero-shot error (no search) as the library grows: learned states, + sweep, + solved targets;
- the latent dimension rho = 2..7 at ``budget_rollouts`` per target, CMA-ES and gradient search;
- Fig. 11 with the library start: latent spaces of 8 and of 4 learned states, 50 iterations;

and on the first seed only, the paper-literal Fig. 9 (targets on four smaller circles) and Fig. 11
(mean initialization, whole plane). Every CMA-ES search of a seed runs in lock step with the
others, one batched rollout per iteration for all of them (`generalization.lockstep`). A seed's
results are written to ``generalization/seed{s}/study.json`` and reused when present.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..generalization.experiment import SearchSettings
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
    """The searches of the reproduction.

    Attributes:
        new_targets: targets drawn uniformly inside the circle, per target set.
        heldout_target_seed: seed of the second target set (no setting was chosen on it).
        iterations: iterations of the headline searches (the paper's 10).
        long_iterations: CMA-ES iterations of Fig. 11 (50).
        popsize: CMA-ES candidates per target and iteration (the paper's 10).
        circle_radii_m: radii of the Fig. 9 circles, m.
        targets_per_circle: targets on each Fig. 9 circle.
        search: the default search (``generalize``'s defaults).
        latent_dims: latent dimensions of the rho study.
        budget_rollouts: rollout-equivalents per target in the rho study (sweep share included).
        plane_iterations: gradient-search iterations at rho = 2 (the plane's optimum).
        growth: library sizes (solved targets added) at which the zero-shot error is measured.
        growth_target_seed: seed of the targets solved to grow the library.
        batch_rows: rollouts per call (None: every call as it comes); with a compiled plant, one
            size means one compilation.
    """

    new_targets: int = 40
    heldout_target_seed: int = 7
    iterations: int = 10
    long_iterations: int = 50
    popsize: int = 10
    circle_radii_m: tuple[float, ...] = (0.12, 0.10, 0.08, 0.06)
    targets_per_circle: int = 8
    search: SearchSettings = field(default_factory=SearchSettings)
    latent_dims: tuple[int, ...] = (2, 3, 4, 5, 6, 7)
    budget_rollouts: int = 100
    plane_iterations: int = 20
    growth: tuple[int, ...] = (40, 100, 200)
    growth_target_seed: int = 2023
    batch_rows: int | None = None

    def __post_init__(self) -> None:
        for name in ("new_targets", "iterations", "long_iterations", "targets_per_circle",
                     "budget_rollouts", "plane_iterations"):  # fmt: skip
            check_int(name, getattr(self, name), 1)
        check_int("popsize", self.popsize, 2)
        check_int("heldout_target_seed", self.heldout_target_seed, 0)
        check_int("growth_target_seed", self.growth_target_seed, 0)
        if self.heldout_target_seed == TARGET_SAMPLE_SEED:
            raise ValueError(f"heldout_target_seed must differ from {TARGET_SAMPLE_SEED}")
        for r in self.circle_radii_m:
            if not 0 < r < 0.14:
                raise ValueError(f"circle radii must be in (0, 0.14) m, got {r!r}")
        if not isinstance(self.search, SearchSettings):
            raise ValueError(f"search must be a SearchSettings, got {type(self.search).__name__}")
        if any(isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 7
               for r in self.latent_dims):  # fmt: skip
            raise ValueError(f"latent_dims must be integers in 1..7, got {self.latent_dims!r}")
        if list(self.growth) != sorted(set(self.growth)) or any(g < 1 for g in self.growth):
            raise ValueError(f"growth must be increasing positive sizes, got {self.growth!r}")
        if self.batch_rows is not None:
            check_int("batch_rows", self.batch_rows, 1)

    @classmethod
    def quick(cls) -> GeneralizationSettings:
        return cls(
            new_targets=8, iterations=3, long_iterations=6, targets_per_circle=2,
            search=SearchSettings(sweep=64), latent_dims=(2, 3), plane_iterations=4,
            growth=(8,), budget_rollouts=40,
        )  # fmt: skip


Settings = GeneralizationSettings
"""This experiment's settings (the name every experiment module exports)."""


def jobs(ctx: Context) -> list:
    return []


def _positions(task, pairs) -> torch.Tensor:
    a = torch.tensor([p[0] for p in pairs], dtype=torch.float64) * math.pi / 180
    r = torch.tensor([p[1] for p in pairs], dtype=torch.float64)
    return task.start_hand(dtype=torch.float64) + r[:, None] * torch.stack([a.cos(), a.sin()], -1)


def _seed_study(ctx: Context, seed: int, first: bool) -> dict:
    """Every search of one seed (see the module docstring); JSON-ready."""
    from ..generalization import studies as st
    from ..generalization.experiment import load_run, prepare_search

    s = ctx.settings.generalization
    rows = s.batch_rows
    t_start = time.perf_counter()
    base = load_run(ctx.main_run(seed), "all", 2, ctx.device)
    if ctx.settings.compile_plant and rows is not None:
        base.setup.arm.compile(layout="batch-last")
    task = base.setup.task
    T = _positions(task, uniform_in_circle(s.new_targets, 0.14, TARGET_SAMPLE_SEED))
    H = _positions(task, uniform_in_circle(s.new_targets, 0.14, s.heldout_target_seed))
    n_grow = max(s.growth, default=0)
    G = (
        _positions(task, uniform_in_circle(n_grow, 0.14, s.growth_target_seed))
        if n_grow
        else torch.zeros(0, 2, dtype=torch.float64)
    )
    sets = {"tuned": T, "heldout": H}
    d = s.search  # the defaults
    rho_d = d.latent_dim
    rhos = sorted(set(s.latent_dims) | {2, rho_d})
    runs = st.spaces_of(base, rhos)
    for b in ("A,C,E,G", "B,D,F,H"):
        runs[b] = dataclasses.replace(
            load_run(ctx.main_run(seed), b, 2, ctx.device), setup=base.setup
        )
    paper = SearchSettings.paper(iterations=s.iterations, popsize=s.popsize, seed=seed)
    lib_cfg = dataclasses.replace(d, seed=seed)
    libs, lib_time = {}, {}
    for key in [*rhos, "A,C,E,G", "B,D,F,H"]:
        rho = key if isinstance(key, int) else 2
        libs[key], lib_time[key] = st.library_for(
            runs[key], dataclasses.replace(lib_cfg, latent_dim=rho), rows
        )

    plan: dict[str, tuple] = {}  # name -> (run key, settings, targets, library key)

    def add(name, key, settings, targets, lib_key=None):
        plan[name] = (key, settings, targets, lib_key)

    for name, t in sets.items():
        add(f"paper/{name}", 2, paper, t)
        add(f"paper_bounded/{name}", 2, dataclasses.replace(paper, search_margin=0.25), t)
        add(f"default/{name}", rho_d, dataclasses.replace(d, seed=seed), t, rho_d)
        lib_cm = dataclasses.replace(d, method="cmaes", latent_dim=2, iterations=s.iterations,
                                     popsize=s.popsize, seed=seed)  # fmt: skip
        add(f"library_cmaes/{name}", 2, lib_cm, t, 2)
        lm2 = dataclasses.replace(d, method="gradient", latent_dim=2,
                                  iterations=s.plane_iterations, seed=seed)  # fmt: skip
        add(f"gradient_rho2/{name}", 2, lm2, t, 2)
    add("paper_random/tuned", 2, dataclasses.replace(paper, init="random"), T)
    for b, key in (("all", 2), ("A,C,E,G", "A,C,E,G"), ("B,D,F,H", "B,D,F,H")):
        f11 = dataclasses.replace(d, method="cmaes", latent_dim=2, iterations=s.long_iterations,
                                  popsize=s.popsize, seed=seed, basis=b)  # fmt: skip
        add(f"fig11_library/{b}", key, f11, T, key)
        if first:
            lit = dataclasses.replace(paper, init="mean", iterations=s.long_iterations, basis=b)
            add(f"fig11_paper/{b}", key, lit, T)
    if first:
        circles = torch.cat(
            [_positions(task, [(k * 360.0 / s.targets_per_circle, r)
                               for k in range(s.targets_per_circle)])
             for r in s.circle_radii_m]
        )  # fmt: skip
        add("paper/circles", 2, paper, circles)
    for r in s.latent_dims:
        share = libs[r].size / T.shape[0]
        for method in ("cmaes", "gradient"):
            cfg = dataclasses.replace(d, method=method, latent_dim=r, popsize=s.popsize,
                                      seed=seed)  # fmt: skip
            cfg = dataclasses.replace(cfg, iterations=st.budget_iterations(cfg, s.budget_rollouts,
                                                                           share))  # fmt: skip
            add(f"rho/{method}/{r}", r, cfg, T, r)

    preps, names = [], []
    for name, (key, cfg, t, lk) in plan.items():
        preps.append(prepare_search(runs[key], cfg, t, None if lk is None else libs[lk], rows))
        names.append(name)
    # the defaults alone first: their wall time is their own
    t_alone = {}
    found = {}
    for name in ("default/tuned", "default/heldout"):
        i = names.index(name)
        found[name] = st.run_prepared([preps[i]], rows)[0]
        t_alone[name] = found[name]["search_time_s"]
    rest = [i for i, n in enumerate(names) if n not in found]
    for i, f in zip(rest, st.run_prepared([preps[i] for i in rest], rows), strict=True):
        found[names[i]] = f
    out: dict = {"searches": {}}
    for name, (_key, cfg, _, lk) in plan.items():
        share = 0 if lk is None else libs[lk].size
        ltime = 0.0 if lk is None else lib_time[lk]
        summ = st.summary_of(found[name], cfg, share, ltime, None if lk is None else libs[lk])
        out["searches"][name] = st.public(summ)
    for name in ("default/tuned", "default/heldout"):
        out["searches"][name]["wall_time_s"] = t_alone[name] + lib_time[rho_d]
    for name in sets:
        out.setdefault("plane_optimum", {})[name] = st.plane_optimum(
            [out["searches"][k] for k in (f"library_cmaes/{name}", f"gradient_rho2/{name}")]
            + ([out["searches"]["fig11_library/all"]] if name == "tuned" else [])
        )
    out["growth"] = st.zero_shot_growth(
        runs[rho_d], dataclasses.replace(d, seed=seed), sets, G, s.growth,
        library=libs[rho_d], batch_rows=rows,
    )  # fmt: skip
    out["library"] = {
        "size": libs[2].size,
        "hand_pos_m": libs[2].hand_pos_m.tolist(),
        "source": libs[2].source.tolist(),
        "build_time_s": lib_time[2],
    }
    out["latent"] = {
        "explained_variance": float(runs[2].latent.explained_variance_ratio.sum()),
        "explained_variance_ratio_7": runs[7].latent.explained_variance_ratio.tolist()
        if 7 in runs
        else None,
    }
    out["wall_time_s"] = time.perf_counter() - t_start
    out["rollouts"] = {n: float(f["problem"].rollouts.sum()) for n, f in found.items()}
    out["_figures"] = {
        "paper": (runs[2], found["paper/tuned"]["result"].w_best),
        "default": (runs[rho_d], found["default/tuned"]["result"].w_best),
        "circles": (runs[2], found["paper/circles"]["result"].w_best) if first else None,
    }
    return out


def run(ctx: Context) -> dict:
    s = ctx.settings.generalization
    write_targets(
        ctx.path("targets", "new_targets_inside.csv"),
        uniform_in_circle(s.new_targets, 0.14, TARGET_SAMPLE_SEED),
        header=("angle_deg", "radius_m"),
    )
    write_targets(
        ctx.path("targets", "new_targets_heldout.csv"),
        uniform_in_circle(s.new_targets, 0.14, s.heldout_target_seed),
        header=("angle_deg", "radius_m"),
    )
    per_seed = {}
    for k, seed in enumerate(ctx.seeds):
        path = ctx.path("generalization", f"seed{seed}", "study.json")
        if path.exists():
            per_seed[seed] = json.loads(path.read_text())
            continue
        ctx.log(f"  generalization: seed {seed}")
        study = _seed_study(ctx, seed, first=k == 0)
        figs = study.pop("_figures")
        _seed_figures(ctx, seed, figs, study)
        path.write_text(json.dumps(study))
        per_seed[seed] = study
    _figures(ctx, per_seed)
    return _results(per_seed, ctx)


# ---------------------------------------------------------------------------- figures
def _seed_figures(ctx: Context, seed: int, figs: dict, study: dict) -> None:
    from ..plotting.generalization import plot_latent_coordinates, plot_library_map
    from ..plotting.learning import plot_reaches

    for label, item in figs.items():
        if item is None:
            continue
        run_, w = item
        setup = run_.setup
        dtype = run_.states.dtype
        lat = run_.latent.to(dtype)
        name = "paper/circles" if label == "circles" else f"{label}/tuned"
        summ = study["searches"][name]
        targets = _targets_of(ctx, name, setup.task)
        start = setup.task.start_hand(dtype=torch.float64).numpy()
        if label == "circles":
            radius = (targets - torch.as_tensor(start)).norm(dim=-1)
            plot_latent_coordinates(
                np.asarray(summ["w_star"]), radius.numpy(), run_.latent.W.numpy(),
                list(run_.basis), ctx.path("generalization", "fig9_latent.png"),
            )  # fmt: skip
            continue
        with torch.no_grad(), setup.arm.eager():
            reach = setup.reacher.reach(lat.decode(w.to(dtype)).to(setup.net.J_p.device))
        what = "the paper's pipeline" if label == "paper" else "the defaults"
        plot_reaches(
            reach.trajectory.hand_position_m.to(torch.float64).cpu().numpy(),
            targets.numpy(),
            start,
            [""] * targets.shape[0],
            ctx.path("generalization", f"fig8_{label}_seed{seed}.png"),
            title=f"{what}, seed {seed}: {pm(summ['mean_error_mm'], summ['std_error_mm'])}",
        )
    lib = study["library"]
    if seed == ctx.seeds[0]:
        setup = figs["paper"][0].setup
        src = np.asarray(lib["source"])
        from ..generalization.library import SOURCES

        plot_library_map(
            np.asarray(lib["hand_pos_m"]), src, SOURCES,
            _targets_of(ctx, "default/tuned", setup.task).numpy(),
            setup.task.start_hand(dtype=torch.float64).numpy(), setup.task.radius_m,
            ctx.path("generalization", "library_map.png"),
            title=f"library of {lib['size']} reaches at rho = 2 (seed {seed}) and the 40 targets",
        )  # fmt: skip


def _targets_of(ctx: Context, name: str, task) -> torch.Tensor:
    s = ctx.settings.generalization
    if name == "paper/circles":
        pairs = [(k * 360.0 / s.targets_per_circle, r) for r in s.circle_radii_m
                 for k in range(s.targets_per_circle)]  # fmt: skip
        return _positions(task, pairs)
    seed = s.heldout_target_seed if name.endswith("heldout") else TARGET_SAMPLE_SEED
    return _positions(task, uniform_in_circle(s.new_targets, 0.14, seed))


def _figures(ctx: Context, per_seed: dict) -> None:
    from ..plotting.generalization import (
        plot_error_vs_latent_dim,
        plot_error_vs_rollouts,
        plot_loss_per_iteration,
        plot_zero_shot_vs_library_size,
    )

    seeds = list(per_seed)
    S = [per_seed[k]["searches"] for k in seeds]
    curves = {
        "inverse-distance (idw)": [np.asarray(x["paper/tuned"]["curve"]["mean_best_loss"])
                                   for x in S],
        "random": [np.asarray(x["paper_random/tuned"]["curve"]["mean_best_loss"]) for x in S],
    }  # fmt: skip
    plot_loss_per_iteration(
        curves, ctx.path("generalization", "fig10_idw_vs_random.png"),
        title=f"paper's pipeline, {len(seeds)} seeds",
    )  # fmt: skip
    labels = {"all": "8 learned states", "A,C,E,G": "4 states: A, C, E, G",
              "B,D,F,H": "4 states: B, D, F, H"}  # fmt: skip
    lib_curves = {
        labels[b]: [np.asarray(x[f"fig11_library/{b}"]["curve"]["mean_best_loss"]) for x in S]
        for b, _ in BASES
    }
    plot_loss_per_iteration(
        lib_curves, ctx.path("generalization", "fig11_latent_bases_library.png"),
        title=f"library start, CMA-ES, {len(seeds)} seeds",
    )  # fmt: skip
    first = S[0]
    if "fig11_paper/all" in first:
        plot_loss_per_iteration(
            {labels[b]: [np.asarray(first[f"fig11_paper/{b}"]["curve"]["mean_best_loss"])]
             for b, _ in BASES},
            ctx.path("generalization", "fig11_latent_bases.png"),
            title=f"mean initialization (the paper's Fig. 11), seed {seeds[0]}",
        )  # fmt: skip

    def pair(key):
        return [(x[key]["curve"]["rollouts_per_target"], x[key]["curve"]["mean_error_mm"])
                for x in S]  # fmt: skip

    plot_error_vs_rollouts(
        {"paper's pipeline (idw, CMA-ES, rho 2)": pair("paper/tuned"),
         "library + CMA-ES (rho 2)": pair("library_cmaes/tuned"),
         "library + gradient (rho 2)": pair("gradient_rho2/tuned"),
         f"defaults (library + {S[0]['default/tuned']['settings']['method']}, rho "
         f"{S[0]['default/tuned']['settings']['latent_dim']})": pair("default/tuned")},
        ctx.path("generalization", "error_vs_rollouts.png"),
        title=f"40 new targets, {len(seeds)} seeds",
    )  # fmt: skip
    gr = [per_seed[k]["growth"] for k in seeds]
    plot_zero_shot_vs_library_size(
        [g["library_size"] for g in gr], [g["tuned"] for g in gr], gr[0]["stages"],
        ctx.path("generalization", "zero_shot_vs_library_size.png"),
        title="zero-shot (no search), 40 new targets",
    )  # fmt: skip
    rhos = list(ctx.settings.generalization.latent_dims)
    if not rhos:
        return
    plot_error_vs_latent_dim(
        rhos,
        {m: [[x[f"rho/{m}/{r}"]["mean_error_mm"] for r in rhos] for x in S]
         for m in ("cmaes", "gradient")},
        ctx.path("generalization", "error_vs_latent_dim.png"),
        title=f"{ctx.settings.generalization.budget_rollouts} rollouts per target",
    )  # fmt: skip


# ---------------------------------------------------------------------------- results and rows
def _per_seed(per_seed: dict, key: str, field_: str = "mean_error_mm") -> list[float]:
    return [per_seed[k]["searches"][key][field_] for k in per_seed]


def _pooled(per_seed: dict, key: str) -> np.ndarray:
    return np.array([per_seed[k]["searches"][key]["errors_mm"] for k in per_seed])


def _results(per_seed: dict, ctx: Context) -> dict:
    s = ctx.settings.generalization
    seeds = list(per_seed)
    res: dict = {
        "n_targets": s.new_targets,
        "target_sample_seed": TARGET_SAMPLE_SEED,
        "heldout_target_seed": s.heldout_target_seed,
        "iterations": s.iterations,
        "long_iterations": s.long_iterations,
        "popsize": s.popsize,
        "defaults": dataclasses.asdict(s.search),
        "seeds": seeds,
        "step_wall_time_s": [per_seed[k]["wall_time_s"] for k in seeds],
    }
    for key in ("paper", "paper_bounded", "default", "library_cmaes", "gradient_rho2"):
        for name in ("tuned", "heldout"):
            e = _pooled(per_seed, f"{key}/{name}")
            res[f"{key}_{name}"] = {
                "mean_error_mm": float(e.mean()),
                "std_error_mm": float(e.std()),
                "per_seed_mm": e.mean(1).tolist(),
                "rollouts_per_target": _per_seed(per_seed, f"{key}/{name}", "rollouts_per_target"),
                "mean_final_speed_mps": _per_seed(
                    per_seed, f"{key}/{name}", "mean_final_speed_mps"
                ),
            }
    res["default_wall_time_s"] = _per_seed(per_seed, "default/tuned", "wall_time_s")
    for name in ("tuned", "heldout"):
        opt = [per_seed[k]["plane_optimum"][name]["mean_error_mm"] for k in seeds]
        lib = res[f"library_cmaes_{name}"]["per_seed_mm"]
        lm_curves = [per_seed[k]["searches"][f"gradient_rho2/{name}"]["curve"]["mean_error_mm"]
                     for k in seeds]  # fmt: skip
        k5 = min(5, len(lm_curves[0])) - 1
        res[f"plane_{name}"] = {
            "optimum_per_seed_mm": opt,
            "library_cmaes_gap_mm": [a - b for a, b in zip(lib, opt, strict=True)],
            "gradient_after_5_mm": [c[k5] for c in lm_curves],
            "gradient_5_gap_mm": [c[k5] - o for c, o in zip(lm_curves, opt, strict=True)],
        }
    res["growth"] = {k: per_seed[k]["growth"] for k in seeds}
    res["default_from_grown"] = {
        name: [per_seed[k]["growth"]["search_from_grown"][name]["mean_error_mm"] for k in seeds]
        for name in ("tuned", "heldout")
    }
    res["zero_shot_sweep_mm"] = {
        name: [per_seed[k]["growth"][name][1] for k in seeds] for name in ("tuned", "heldout")
    }
    rhos = list(s.latent_dims)
    res["rho"] = {
        "rho": rhos,
        "budget": s.budget_rollouts,
        **{
            m: [
                [per_seed[k]["searches"][f"rho/{m}/{r}"]["mean_error_mm"] for r in rhos]
                for k in seeds
            ]
            for m in ("cmaes", "gradient")
        },  # fmt: skip
        **{
            f"{m}_rollouts_per_target": [
                per_seed[seeds[0]]["searches"][f"rho/{m}/{r}"]["rollouts_per_target"] for r in rhos
            ]
            for m in ("cmaes", "gradient")
        },  # fmt: skip
    }
    res["fig11_library"] = {
        b: [per_seed[k]["searches"][f"fig11_library/{b}"]["mean_error_mm"] for k in seeds]
        for b, _ in BASES
    }
    first = per_seed[seeds[0]]["searches"]
    if "fig11_paper/all" in first:
        res["fig11_paper"] = {b: first[f"fig11_paper/{b}"]["mean_error_mm"] for b, _ in BASES}
        res["circles_mean_error_mm"] = first["paper/circles"]["mean_error_mm"]
    k5 = min(5, s.iterations)
    idw = np.array([per_seed[k]["searches"]["paper/tuned"]["curve"]["mean_best_loss"][:k5]
                    for k in seeds])  # fmt: skip
    rnd = np.array([per_seed[k]["searches"]["paper_random/tuned"]["curve"]["mean_best_loss"][:k5]
                    for k in seeds])  # fmt: skip
    res["idw_geometric_mean_loss_first_iterations"] = np.exp(np.log(idw).mean(0)).tolist()
    res["random_geometric_mean_loss_first_iterations"] = np.exp(np.log(rnd).mean(0)).tolist()
    res["idw_faster"] = bool(np.all(idw < rnd))
    return res


def _seeds_txt(v) -> str:
    return ", ".join(f"{x:.2f}" for x in v)


def rows(r: dict, ctx: Context) -> list[Row]:
    G = r[NAME]
    seeds = ", ".join(map(str, G["seeds"]))
    n, it = G["n_targets"], G["iterations"]
    d = G["defaults"]
    out = []

    def headline(key, label, mark):
        t, h = G[f"{key}_tuned"], G[f"{key}_heldout"]
        return Row(
            experiment=f"Rapid generalization, {n} new targets, {it} iterations (Fig. 8): {label}",
            paper="0.75 +- 0.67 mm",
            measured=f"{pm(t['mean_error_mm'], t['std_error_mm'])} (per seed "
            f"{_seeds_txt(t['per_seed_mm'])}); held-out targets "
            f"{pm(h['mean_error_mm'], h['std_error_mm'])} "
            f"(per seed {_seeds_txt(h['per_seed_mm'])})",
            setting=f"training seeds {seeds}; {t['rollouts_per_target'][0]:.0f} rollouts per "
            "target"
            + (
                f"; search {_seeds_txt(G['default_wall_time_s'])} s" if key == "default" else ""
            ),  # fmt: skip
            meets=mark(t["per_seed_mm"]),
        )

    out.append(headline("paper", "the paper's pipeline (eqs. 22-23, CMA-ES, whole plane)",
                        lambda v: all(e <= 0.75 for e in v)))  # fmt: skip
    out.append(headline("paper_bounded", "the paper's pipeline in the learned box",
                        lambda v: all(e <= 0.75 for e in v)))  # fmt: skip
    out.append(headline("default", f"defaults ({d['init']} start, {d['method']}, rho "
                        f"{d['latent_dim']})", lambda v: all(e <= 0.75 for e in v)))  # fmt: skip
    out.append(headline("library_cmaes", "library start, CMA-ES, rho 2",
                        lambda v: all(e <= 0.75 for e in v)))  # fmt: skip
    p = G["plane_tuned"]
    out.append(Row(
        experiment=f"Library start + CMA-ES at rho 2, {it} iterations, against the plane's optimum",
        paper="-",
        measured=f"gap {_seeds_txt(p['library_cmaes_gap_mm'])} mm (optimum "
        f"{_seeds_txt(p['optimum_per_seed_mm'])} mm)",
        setting=f"training seeds {seeds}; optimum: best of the rho-2 searches per target",
        meets=None,
    ))  # fmt: skip
    out.append(Row(
        experiment="Gradient search at rho 2 after 5 iterations, against the plane's optimum",
        paper="-",
        measured=f"{_seeds_txt(p['gradient_after_5_mm'])} mm (gap "
        f"{_seeds_txt(p['gradient_5_gap_mm'])} mm)",
        setting=f"training seeds {seeds}; {n} targets",
        meets=None,
    ))  # fmt: skip
    gr = G["growth"]
    stages = next(iter(gr.values()))["stages"]
    zs = [[g["tuned"][i] for g in gr.values()] for i in range(len(stages))]
    out.append(Row(
        experiment=f"Zero-shot (no search), {n} new targets, against the library's size",
        paper="-",
        measured="; ".join(f"{st}: {np.mean(v):.2f} mm" for st, v in zip(stages, zs, strict=True))
        + f" (after the sweep, per seed {_seeds_txt(G['zero_shot_sweep_mm']['tuned'])}; held-out "
        f"{_seeds_txt(G['zero_shot_sweep_mm']['heldout'])})",
        setting=f"training seeds {seeds}; mean over seeds",
        meets=None,
    ))  # fmt: skip
    grown = G["default_from_grown"]
    n_solved = stages[-1].split()[1] if len(stages) > 2 else "0"
    out.append(Row(
        experiment=f"Defaults from a library grown by {n_solved} solved targets",
        paper="-",
        measured=f"{np.mean(grown['tuned']):.2f} mm (per seed {_seeds_txt(grown['tuned'])}); "
        f"held-out {np.mean(grown['heldout']):.2f} mm (per seed {_seeds_txt(grown['heldout'])})",
        setting=f"training seeds {seeds}; the library holds the solved targets' reaches",
        meets=None,
    ))  # fmt: skip
    rho = G["rho"]
    if rho["rho"]:
        cm, gd = np.mean(rho["cmaes"], axis=0), np.mean(rho["gradient"], axis=0)
        best = int(np.argmin(gd))
    out += [] if not rho["rho"] else [Row(
        experiment="Latent dimension rho "
        f"{rho['rho'][0]}-{rho['rho'][-1]}, {rho['budget']} rollouts per target",
        paper="rho = 2 sufficient",
        measured="CMA-ES " + ", ".join(f"{r}: {e:.2f}" for r, e in zip(rho["rho"], cm, strict=True))
        + "; gradient " + ", ".join(f"{r}: {e:.2f}" for r, e in zip(rho["rho"], gd, strict=True))
        + f" mm (best rho {rho['rho'][best]}: per seed "
        f"{_seeds_txt([row[best] for row in rho['gradient']])})",
        setting=f"training seeds {seeds}; mean over seeds; library start",
        meets=None,
    )]  # fmt: skip
    for b, label in BASES:
        v = G["fig11_library"][b]
        out.append(Row(
            experiment=f"Latent space of {label} learned states, {G['long_iterations']} "
            "iterations, library start (Fig. 11)",
            paper="below 1 mm",
            measured=f"{_seeds_txt(v)} mm (per seed)",
            setting=f"training seeds {seeds}; CMA-ES",
            meets=all(e < 1.0 for e in v),
        ))  # fmt: skip
    if "fig11_paper" in G:
        for b, label in BASES:
            e = G["fig11_paper"][b]
            out.append(Row(
                experiment=f"Latent space of {label} learned states, {G['long_iterations']} "
                "iterations, mean start (Fig. 11 as in the paper)",
                paper="below 1 mm",
                measured=f"{e:.2f} mm",
                setting=f"training seed {G['seeds'][0]} only; whole plane",
                meets=e < 1.0,
            ))  # fmt: skip
    out.append(Row(
        experiment="Inverse-distance faster than random initialization (Fig. 10)",
        paper="idw lower loss in the first iterations",
        measured="geometric-mean best loss, iterations 1-5: idw "
        + "/".join(f"{v:.1e}" for v in G["idw_geometric_mean_loss_first_iterations"])
        + ", random "
        + "/".join(f"{v:.1e}" for v in G["random_geometric_mean_loss_first_iterations"])
        + " m^2",
        setting=f"training and search seeds {seeds}",
        meets=G["idw_faster"],
    ))  # fmt: skip
    return out


FIGURES = (
    Figure("generalization/fig8_paper_seed{s}.png", "fig8_new_targets_seed{s}.png",
           "Fig. 8: reaches to the 40 new targets, the paper's pipeline, 10 iterations.", 8.0),
    Figure("generalization/fig8_default_seed{s}.png", "fig8_new_targets_defaults_seed{s}.png",
           "Fig. 8 with the defaults (library start, gradient search).", 8.1),
    Figure("generalization/fig9_latent.png", "fig9_latent_coordinates.png",
           "Fig. 9: the optimal latent coordinates of targets on four smaller circles, beside the "
           "learned ones.", 9.0),
    Figure("generalization/fig10_idw_vs_random.png", "fig10_idw_vs_random.png",
           "Fig. 10: best loss per iteration from the inverse-distance start and from random "
           "starts.", 10.0),
    Figure("generalization/fig11_latent_bases.png", "fig11_latent_bases.png",
           "Fig. 11: best loss per iteration in latent spaces of 8 and of 4 learned states, mean "
           "start, first seed.", 11.0),
    Figure("generalization/fig11_latent_bases_library.png", "fig11_latent_bases_library.png",
           "Fig. 11 with the library start, every seed.", 11.1),
    Figure("generalization/error_vs_rollouts.png", "generalization_error_vs_rollouts.png",
           "Mean final error against rollouts per target: the paper's pipeline, the library start "
           "with CMA-ES and with the gradient search, and the defaults.", 11.2),
    Figure("generalization/zero_shot_vs_library_size.png", "generalization_zero_shot.png",
           "Zero-shot error (no search) against the size of the initial-state library.", 11.3),
    Figure("generalization/library_map.png", "generalization_library_map.png",
           "Where the library's reaches end over the workspace, first seed.", 11.4),
    Figure("generalization/error_vs_latent_dim.png", "generalization_latent_dim.png",
           "Mean final error against the latent dimension at 100 rollouts per target.", 11.5),
)  # fmt: skip
