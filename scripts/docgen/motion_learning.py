"""docs/experiments/motion_learning.md: Figs. 4-7, from the reproduction's data.

The per-run measures that the learning step's summary lacks (wall time to 1 mm, divergence
resets, updates) come from the node-perturbation runs of the BPTT comparison, which are the
learning step's own runs (``results["bptt"]["runs"]["node perturbation"]``); seeds run outside
the reproduction from ``docs/data/learner_comparison.json``.
"""

from __future__ import annotations

import json

from .common import DATA, FIG4_MM, _mm, _table

LEARNER = DATA.parent / "learner_comparison.json"


def _int(v) -> str:
    """An integer with a thin space between thousands (``405 600``)."""
    return f"{int(v):,}".replace(",", " ")


def _runs(summary: dict) -> dict[int, dict]:
    """The node-perturbation runs of the reproduction by seed ({} if the data lack them)."""
    B = summary["results"].get("bptt", {})
    return {int(r["seed"]): r for r in B.get("runs", {}).get("node perturbation", [])}


def _extra_runs(summary: dict) -> list[dict]:
    """Node-perturbation runs of seeds the reproduction did not train (learner comparison)."""
    if not LEARNER.exists():
        return []
    seeds = set(summary["settings"]["seeds"])
    runs = json.loads(LEARNER.read_text())["runs"].get("node perturbation", [])
    return [r for r in runs if int(r["seed"]) not in seeds]


def learning_table(summary: dict) -> str:
    """Figs. 4-5: per seed the final error, the first evaluation at 1 mm, times, floor, resets."""
    L = summary["results"]["learning"]
    runs = _runs(summary)
    rows = []
    for i, s in enumerate(L["seeds"]):
        first = L["first_episode_below_mm"][i].get("1")
        r = runs.get(int(s), {})
        t1 = r.get("first_1mm_wall_time_s")
        rows.append(
            [
                str(s),
                f"{_mm(L['mean_error_mm_per_seed'][i])} ± {_mm(L['std_error_mm_per_seed'][i])} mm",
                "not reached"
                if first is None
                else f"episode {_int(first)}" + (f" ({t1:.0f} s)" if t1 is not None else ""),
                f"{L['wall_time_s'][i]:.0f} s",
                f"{L['exec_floor_mean_mm'][i]:.3f} mm",
                str(r.get("divergence_resets", "-")),
            ]
        )
    rows.append(["paper", f"{FIG4_MM:.2f} ± 0.83 mm", "", "", "", ""])
    head = ["seed", "final mean error (8 targets)", "first evaluation at or below 1 mm",
            "wall time of the run", "floor near the learned states",
            "divergence resets"]  # fmt: skip
    return _table(head, rows)


def learning_values(summary: dict) -> dict[str, str]:
    """Inline numbers of the motion-learning page."""
    R = summary["results"]
    L = R.get("learning")
    need = ("seeds", "episodes_per_s", "first_episode_below_mm", "mean_error_mm_per_seed")
    if not L or any(k not in L for k in need):
        return {}
    runs = _runs(summary)
    out = {}
    e = L["episodes"][0]
    r0 = runs.get(int(L["seeds"][0]), {})
    updates = r0.get("updates")
    out["learning-budget"] = _int(e) + (
        f" episodes per run ({updates} updates of {e // updates} episodes)"
        if updates
        else " episodes"
    )
    eps = L["episodes_per_s"]
    out["learning-rate"] = f"{min(eps):.0f}-{max(eps):.0f}"
    out["learning-eval-every"] = _int(summary["settings"]["learning"]["eval_every"])
    firsts = [f.get("1") for f in L["first_episode_below_mm"]]
    reached = [f for f in firsts if f is not None]
    n = len(firsts)
    t1 = [runs[int(s)]["first_1mm_wall_time_s"] for s in L["seeds"] if int(s) in runs]
    t1 = [t for t in t1 if t is not None]
    out["learning-reach-1mm"] = (
        f"{'all' if len(reached) == n else len(reached)} of the {n} seeds reach 1 mm"
        + (
            f", at episodes {_int(min(reached))} to {_int(max(reached))}"
            + (f" ({min(t1):.0f}-{max(t1):.0f} s of wall time)" if t1 else "")
            if reached
            else ""
        )
    )
    resets = {int(s): r.get("divergence_resets", 0) for s, r in runs.items()}
    guarded = [s for s, k in sorted(resets.items()) if k]
    calm = [s for s, k in sorted(resets.items()) if not k]
    if runs:
        i = {int(s): j for j, s in enumerate(L["seeds"])}
        txt = []
        for s in guarded:
            txt.append(
                f"seed {s} returns to its best weights {resets[s]} times (each time at half the "
                f"step) and ends at {_mm(L['mean_error_mm_per_seed'][i[s]])} mm"
            )
        if calm:
            word = "seed" if len(calm) == 1 else "seeds"
            txt.append(f"{word} {', '.join(map(str, calm))} never trigger the guard")
        out["learning-resets"] = "; ".join(txt)
    extra = _extra_runs(summary)
    if extra:
        out["learning-extra-seeds"] = "; ".join(
            f"seed {r['seed']}: {_mm(r['final_error_mm'])} mm, 1 mm at episode "
            + (_int(r["first_1mm_episode"]) if r.get("first_1mm_episode") else "never")
            + f", {r.get('divergence_resets', 0)} resets"
            for r in extra
        )
    U = R.get("untrained_targets")
    if U:
        a = U["angles_deg"]
        out["fig6-angles"] = f"{a[0]:g}° + {a[1] - a[0]:g}° k"
        out["fig6-n"] = str(U["n_targets"])
        out["fig6-error"] = f"{_mm(U['mean_error_mm'])} ± {_mm(U['std_error_mm'])}"
    C = R.get("compare")
    if C:
        out["fig7-episodes"] = _int(C["episodes"])
    return out


def untrained_table(summary: dict) -> str:
    """Fig. 6 per seed."""
    U = summary["results"]["untrained_targets"]
    seeds = summary["settings"]["seeds"]
    head = ["seed"] + [str(s) for s in seeds] + ["all"]
    row = [f"mean error, {U['n_targets']} untrained targets"]
    row += [f"{_mm(v)} mm" for v in U["mean_error_mm_per_seed"]]
    row += [f"{_mm(U['mean_error_mm'])} ± {_mm(U['std_error_mm'])} mm"]
    return _table(head, [row])


def _sci(v: float) -> str:
    return f"{v:.1e}".replace("e-0", "e-")


def compare_table(summary: dict) -> str:
    """Fig. 7: loss at fractions of the budget per seed, and the final error, one RNN and two."""
    C = summary["results"]["compare"]
    seeds = summary["settings"]["seeds"]
    fr = C["fractions"]
    head = [""] + [f"mean loss at {f * 100:.0f}% of the budget (m²)" for f in fr]
    head += ["final mean error"]
    rows = []
    for name in ("two RNNs", "one RNN"):
        per = C["loss_at_fraction_per_seed"][name]  # [seed][fraction]
        cells = [", ".join(_sci(per[s][j]) for s in range(len(per))) for j in range(len(fr))]
        err = ", ".join(f"{v:.1f}" for v in C["final_mean_error_mm"][name])
        rows.append([f"{name} (seeds {', '.join(map(str, seeds))})"] + cells + [f"{err} mm"])
    return _table(head, rows)


def bptt_values(summary: dict) -> dict[str, str]:
    """The wall time of BPTT's default budget, from the learner comparison's full-budget runs."""
    if not LEARNER.exists():
        return {}
    runs = json.loads(LEARNER.read_text())["runs"].get("BPTT", [])
    if not runs:
        return {}
    full = max(r["episodes"] for r in runs)
    t = [r["wall_time_s"] for r in runs if r["episodes"] == full]
    seeds = [str(r["seed"]) for r in runs if r["episodes"] == full]
    word = "seed" if len(seeds) == 1 else "seeds"
    reached = [r for r in runs if r.get("first_1mm_episode") is not None]
    ep = [r["first_1mm_episode"] for r in reached]
    return {
        "bptt-default-time": f"{_int(min(t))}-{_int(max(t))} s on one thread for {word} "
        f"{', '.join(seeds)} of the learner comparison, on two shared cores",
        "bptt-converged": f"{len(reached)} of {len(runs)} seeds ("
        + ", ".join(str(r["seed"]) for r in runs)
        + ") reached 1 mm"
        + (f", after {_int(min(ep))} to {_int(max(ep))} episodes" if ep else "")
        + f"; final errors {_mm(min(r['final_error_mm'] for r in runs))} to "
        f"{_mm(max(r['final_error_mm'] for r in runs))} mm; budgets: "
        + "; ".join(
            f"{_int(e)} episodes for seeds "
            + ", ".join(str(r["seed"]) for r in runs if r["episodes"] == e)
            for e in sorted({r["episodes"] for r in runs})
        ),
    }
