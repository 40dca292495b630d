"""docs/experiments/generalization.md: the latent-dimension table, the searches, Fig. 11."""

from __future__ import annotations

import math

import numpy as np

from .common import BASES, _by_seed, _f, _table

SEARCHES = (
    ("paper", "the paper's pipeline: eqs. (22)-(23), CMA-ES, rho 2, whole plane"),
    ("paper_bounded", "the same in the box"),
    ("library_cmaes", "library start, CMA-ES, rho 2"),
    ("gradient_rho2", "library start, gradient search, rho 2, {plane} iterations"),
    ("default", "the defaults: {init} start, {method} search, rho {rho}"),
)


def _plane(G: dict) -> dict[str, list[float]]:
    """The plane's optimum on the tuned targets per seed: speed (m/s), its price and error (mm)."""
    p = G["plane_tuned"]
    gam = G.get("eq32_gamma")
    speed = p.get("optimum_mean_final_speed_mps")
    price = (
        [math.sqrt(gam["gamma2_s2"] / gam["gamma1"]) * v * 1e3 for v in speed]
        if speed and gam
        else None
    )
    return {"speed": speed, "price": price, "error": p["optimum_per_seed_mm"]}


def generalization_values(summary: dict) -> dict[str, str]:
    """Inline numbers of docs/experiments/generalization.md."""
    G = summary["results"].get("generalization")
    if not G or "plane_tuned" not in G:
        return {}
    p = _plane(G)
    seeds = ", ".join(map(str, G["seeds"]))
    missing = "(not in this run's data)"
    return {
        "generalization-seeds": seeds,
        "plane-speeds": " / ".join(f"{v:.3f}" for v in p["speed"]) if p["speed"] else missing,
        "plane-price": " / ".join(_f(v) for v in p["price"]) if p["price"] else missing,
        "plane-optimum": " / ".join(_f(v) for v in p["error"]),
        "rho-budget": f"{G['rho']['budget']}",
    }


def rho_table(summary: dict) -> str:
    """Final error against the latent dimension, CMA-ES and gradient search, per seed and mean."""
    G = summary["results"]["generalization"]
    rho, seeds = G["rho"], G["seeds"]
    head = ["rho"] + [f"CMA-ES, seed {s}" for s in seeds] + ["CMA-ES, mean"]
    head += [f"gradient, seed {s}" for s in seeds] + ["gradient, mean"]
    head += ["rollouts per target (CMA-ES / gradient)"]
    rows = []
    for j, r in enumerate(rho["rho"]):
        c = [row[j] for row in rho["cmaes"]]
        g = [row[j] for row in rho["gradient"]]
        rows.append(
            [str(r)] + [_f(x) for x in c] + [_f(float(np.mean(c)))]
            + [_f(x) for x in g] + [_f(float(np.mean(g)))]
            + [f"{rho['cmaes_rollouts_per_target'][j]:.0f} / "
               f"{rho['gradient_rollouts_per_target'][j]:.0f}"]
        )  # fmt: skip
    return (
        _table(head, rows)
        + f"\n\nMean final error (mm) over the {G['n_targets']} targets of Fig. 8 at a budget of "
        f"{rho['budget']} rollout-equivalents per target (the library's sweep share included), "
        "library start."
    )


def generalization_results(summary: dict) -> str:
    """The searches, the plane's optimum, zero-shot against library size, Fig. 11."""
    G = summary["results"]["generalization"]
    st = summary["settings"].get("generalization", {})
    seeds, nt, it = G["seeds"], G["n_targets"], G["iterations"]
    d = G["defaults"]
    sd = [f"seed {s}" for s in seeds]
    quick = " (a `--quick` run: its numbers only show that the pipeline runs)"
    quick = quick if summary.get("quick") else ""
    lines = [
        f"From the reproduction of [the results](../results.md){quick}: "
        f"training seeds {', '.join(map(str, seeds))}, the {nt} targets of Figs. 8-11 (seed "
        f"{G['target_sample_seed']}, on which the defaults were chosen) and {nt} held-out targets "
        f"(seed {G['heldout_target_seed']}). Mean final error in mm; {it} iterations unless said "
        "otherwise.",
        "",
    ]
    rows = []
    for key, label in SEARCHES:
        t, h = G[f"{key}_tuned"], G[f"{key}_heldout"]
        lab = label.format(plane=st.get("plane_iterations", "?"), init=d["init"],
                           method=d["method"], rho=d["latent_dim"])  # fmt: skip
        rows.append(
            [lab] + [_f(x) for x in t["per_seed_mm"]]
            + [f"{_f(t['mean_error_mm'])} ± {_f(t['std_error_mm'])}",
               " / ".join(_f(x) for x in h["per_seed_mm"]),
               f"{_f(h['mean_error_mm'])} ± {_f(h['std_error_mm'])}",
               " / ".join(f"{x:.0f}" for x in t["rollouts_per_target"])]
        )  # fmt: skip
    head = ["search"] + sd + ["all", "held-out, per seed", "held-out, all"]
    lines += [_table(head + ["rollouts per target"], rows), ""]
    p = _plane(G)
    k5 = min(5, st.get("plane_iterations", 5))  # experiments.generalization's "after 5"
    rows = []
    for name, label in (("tuned", "targets of Fig. 8"), ("heldout", "held-out targets")):
        q = G[f"plane_{name}"]
        rows.append([f"the plane's optimum, {label}"] + [_f(x) for x in q["optimum_per_seed_mm"]])
        rows.append([f"library + CMA-ES ({it} iterations) above it"]
                    + [_f(x) for x in q["library_cmaes_gap_mm"]])  # fmt: skip
        rows.append([f"gradient search, rho 2, after {k5} iterations, above it"]
                    + [_f(x) for x in q["gradient_5_gap_mm"]])  # fmt: skip
    if p["speed"]:
        rows.append(["mean final speed of the optimum (m/s), targets of Fig. 8"]
                    + [f"{v:.3f}" for v in p["speed"]])  # fmt: skip
        rows.append(["its price in eq. (32), mm of position error"] + [_f(v) for v in p["price"]])
    lines += [
        "The plane's optimum (per target the lowest loss of the rho-2 searches) and how far above "
        "it the rho-2 searches end (mm):",
        "",
        _table([""] + sd, rows),
        "",
    ]
    gr = _by_seed(G["growth"])
    rows = []
    for i, stage in enumerate(gr[0]["stages"]):
        v = [g["tuned"][i] for g in gr]
        h = [g["heldout"][i] for g in gr]
        rows.append(
            [f"{stage} ({gr[0]['library_size'][i]} entries)"] + [_f(x) for x in v]
            + [_f(float(np.mean(v))), _f(float(np.mean(h)))]
        )  # fmt: skip
    lines += [
        "Zero-shot (no search) against the library's size:",
        "",
        _table(["library"] + sd + ["mean", "held-out, mean"], rows),
        "",
    ]
    grown = G["default_from_grown"]
    rows = [
        [label] + [_f(x) for x in grown[name]] + [_f(float(np.mean(grown[name])))]
        for name, label in (("tuned", "targets of Fig. 8"), ("heldout", "held-out targets"))
    ]
    lines += [
        "The defaults from the grown library (the solved targets' reaches added):",
        "",
        _table(["targets"] + sd + ["mean"], rows),
        "",
    ]
    rows = []
    for b, label in BASES:
        lib = G["fig11_library"][b]
        paper = G.get("fig11_paper", {}).get(b)
        rows.append([label] + [_f(x) for x in lib] + ["-" if paper is None else _f(paper)])
    lines += [
        f"Fig. 11, {G['long_iterations']} CMA-ES iterations: the library start in the box per "
        f"seed, and the paper's mean start in the whole plane (seed {seeds[0]} only):",
        "",
        _table(
            ["latent space"] + [f"library, {s}" for s in sd] + [f"mean start, seed {seeds[0]}"],
            rows,
        ),  # fmt: skip
    ]
    return "\n".join(lines)
