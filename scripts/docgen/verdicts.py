"""The verdict box of README.md and docs/index.md: the paper's claims and the project's goals.

A claim of the paper is classified from the current code's reproduction only (``summary``):

- ``reproduced``: the paper's mark met on every seed of the run;
- ``deviation``: the same, under a named deviation (the library start, the gradient search);
- ``trend``: the paper shows a trend and gives no number, and the run shows the same trend;
- ``partly``: the mark met on some seeds only, or measured on fewer seeds than the run has;
- ``not``: the mark missed on every seed run, with the measured reason linked.

The project's own goals (not in the paper) are ``met`` or ``unmet`` on the same every-seed rule,
in a list of their own. Runs of other code or on other machines (``others``) decide nothing: they
are robustness notes, each with its commit. The conditions every result rests on (the execution
network's initialization, the batched learning rule) are one sentence above the lists.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass

import numpy as np

from .common import (
    BPTT_GOAL_MM,
    DEFAULT_GOAL_MM,
    DEFAULT_SEED_MM,
    FIG4_MM,
    FIG8_MM,
    LONG_MM,
    RHO_MARK,
    _by_seed,
    _code,
    _every,
    _floor_span,
    _minutes,
    _mm,
    _norms,
    _rho_span,
    _seeds_note,
    _span,
)

PAPER = ("reproduced", "deviation", "trend", "partly", "not")
GOALS = ("met", "unmet")


@dataclass
class Verdict:
    """One claim as measured.

    ``status``: for the paper's claims one of ``PAPER`` ("reproduced", "deviation", "trend",
    "partly", "not"); for the project's own goals beyond the paper "met" or "unmet".
    ``short``: a few words for the five-line summary (empty: not listed there).
    """

    key: str
    status: str
    text: str
    short: str = ""


def classify(oks: list[bool], n_seeds: int, deviation: bool = False) -> str:
    """The status of a claim from one "meets the mark" per seed measured.

    Every seed of the run met: "reproduced" (or "deviation"); none met, on every seed: "not";
    anything else, fewer seeds measured included: "partly".
    """
    if len(oks) >= n_seeds and all(oks):
        return "deviation" if deviation else "reproduced"
    if len(oks) >= n_seeds and not any(oks):
        return "not"
    return "partly"


def _k_of_n(oks: list[bool], seeds: list[int]) -> str:
    """ "met on k of n seeds" where some seeds miss, "seed 0 only" where fewer were run."""
    if len(oks) < len(seeds):
        return _seeds_note(len(oks), seeds)
    if all(oks) or not any(oks):
        return "per seed"
    return f"per seed, met on {sum(oks)} of {len(oks)}"


def _n_sets() -> int:
    """The number of eigenvector sets of Fig. 12 (``eigen_direction_sets``' default)."""
    from neuromotor.analysis.gramian import eigen_direction_sets

    return int(inspect.signature(eigen_direction_sets).parameters["n_sets"].default)


def _spearman_p(rho: float, n: int) -> float:
    """Two-sided p-value of a Spearman rho over n pairs (scipy's t approximation)."""
    from scipy import stats

    if abs(rho) >= 1:
        return 0.0
    t = rho * math.sqrt((n - 2) / (1 - rho * rho))
    return float(2 * stats.t.sf(abs(t), n - 2))


def verdicts(summary: dict, others: list[dict] | None = None) -> list[Verdict]:
    """The paper's claims and the project's goals, each with its numbers and its status.

    ``others`` is accepted for the callers' sake and decides nothing: see ``robustness_notes``.
    """
    R = summary["results"]
    seeds = list(summary["settings"]["seeds"])
    n = len(seeds)
    out: list[Verdict] = []

    if "learning" in R:
        e = R["learning"]["mean_error_mm_per_seed"]
        oks = [x <= FIG4_MM for x in e]
        out.append(
            Verdict(
                "fig4",
                classify(oks, n),
                f"Fig. 4, the eight targets learned: {_span(e)} mm {_k_of_n(oks, seeds)}; paper "
                f"{FIG4_MM:.2f} ± 0.83 mm.",
                "Fig. 4 (learning A-H)",
            )
        )
    if "compare" in R:
        C = R["compare"]
        per = C.get("loss_at_fraction_per_seed", {})
        if "two RNNs" in per and "one RNN" in per:
            oks = [
                all(a < b for a, b in zip(two, one, strict=True))
                for two, one in zip(per["two RNNs"], per["one RNN"], strict=True)
            ]
        else:
            oks = [bool(C.get("two_faster_every_seed"))] * n
        out.append(
            Verdict(
                "fig7",
                classify(oks, n),
                "Fig. 7: two networks learn faster than one"
                + (
                    ", at every point of the budget on every seed."
                    if all(oks) and len(oks) >= n
                    else f" ({_k_of_n(oks, seeds)})."
                ),
                "Fig. 7 (two networks faster than one)",
            )
        )
    G = R.get("generalization")
    if G:
        out += _generalization_verdicts(G, seeds)
    if "learning" in R:
        circles = ""
        if G and "circles_mean_error_mm" in G:
            radii = summary["settings"].get("generalization", {}).get("circle_radii_m", [])
            circles = (
                f"; Fig. 9, the latent coordinates of targets on circles of "
                f"{', '.join(f'{r * 100:g}' for r in radii)} cm lie inside the learned ones "
                f"(reached to {_mm(G['circles_mean_error_mm'])} mm mean)"
            )
        out.append(
            Verdict(
                "fig5-9",
                "trend",
                "Fig. 5, the membrane potentials of both networks through preparation and "
                f"execution (seeds {', '.join(map(str, seeds))}){circles}: figures, no number in "
                "the paper.",
                "Figs. 5 and 9",
            )
        )
    U = R.get("untrained_targets")
    if U:
        out.append(
            Verdict(
                "fig6",
                "trend",
                f"Fig. 6, {U['n_targets']} untrained targets on the circle are reached in the "
                f"right direction: {_mm(U['mean_error_mm'])} ± {_mm(U['std_error_mm'])} mm "
                f"(per seed {_span(U['mean_error_mm_per_seed'])}); the paper shows the reaches "
                "without a number.",
                "Fig. 6",
            )
        )
    F = R.get("fault_tolerance")
    if F:
        out += _fault_tolerance_verdicts(F, seeds)
    if G:
        out.append(_default_search_goal(G, seeds))
    B = R.get("bptt")
    if B:
        b = [m["final_error_mm"] for m in B["runs"]["BPTT"]]
        nps = [m["final_error_mm"] for m in B["runs"]["node perturbation"]]
        ratio = B.get("ratio", {}).get("first_1mm_episode")
        ok = len(b) >= n and _every(b, lambda x: x <= BPTT_GOAL_MM)
        out.append(
            Verdict(
                "bptt",
                "met" if ok else "unmet",
                f"BPTT, the same network trained by gradients "
                f"({B['runs']['BPTT'][0]['episodes']} episodes): {_span(b)} mm "
                f"{_seeds_note(len(b), seeds)}, node perturbation {_span(nps)} mm"
                + (
                    ""
                    if ratio is None
                    else f"; episodes to 1 mm, median BPTT / node perturbation {ratio:.3f}"
                )  # fmt: skip
                + f"; goal ≤ {BPTT_GOAL_MM} mm on every seed.",
            )
        )
    H = R.get("human_like")
    if H:
        out += _human_like_goals(H, seeds)
    return out


def _generalization_verdicts(G: dict, seeds: list[int]) -> list[Verdict]:
    """Figs. 8, 10 and 11: the paper's pipeline as written, and from the library start."""
    it, long_it, nt = G["iterations"], G["long_iterations"], G["n_targets"]
    n = len(seeds)
    out = []
    ok10 = bool(G.get("idw_faster"))
    n10 = len(G["seeds"])
    out.append(
        Verdict(
            "fig10",
            classify([ok10] * n10, n),
            "Fig. 10: the inverse-distance start leads random starts in iterations 1-5"
            + (
                f", {_seeds_note(n10, seeds).replace('per seed', 'on every seed')}."
                if ok10
                else ", not on every seed and iteration."
            ),  # fmt: skip
            "Fig. 10 (inverse-distance start)",
        )
    )
    why = (
        "the inverse-distance start over learned targets that lie on the circle starts far "
        "from targets inside it ([the first guess]({gen}#choosing-the-defaults))"
    )

    def fig8(key):
        t, h = G[f"{key}_tuned"], G[f"{key}_heldout"]
        return t["per_seed_mm"], h["per_seed_mm"]

    e, h = fig8("paper")
    oks = [x <= FIG8_MM for x in e]
    eb, hb = fig8("paper_bounded")
    okb = [x <= FIG8_MM for x in eb]
    status = classify(oks, n)
    out.append(
        Verdict(
            "fig8",
            status,
            f"Fig. 8, the paper's pipeline (eqs. 22-23, CMA-ES, rho 2, whole plane), {nt} new "
            f"targets after {it} iterations: {_span(e)} mm {_k_of_n(oks, seeds)} (held-out "
            f"targets {_span(h)}); paper {FIG8_MM} ± 0.67 mm"
            + (f". Why: {why}." if status != "reproduced" else "."),
            f"Fig. 8 with the paper's pipeline ({_span(e)} mm per seed against {FIG8_MM})",
        )
    )
    out.append(
        Verdict(
            "fig8-box",
            classify(okb, n, deviation=True),
            f"Fig. 8, the same in the box of the learned states: {_span(eb)} mm "
            f"{_k_of_n(okb, seeds)} (held-out targets {_span(hb)}); paper {FIG8_MM} ± 0.67 mm"
            + (f". Why: {why}." if not any(okb) else "."),
            "",
        )
    )
    if "default_tuned" in G:
        d = G["defaults"]
        e, h = fig8("default")
        oks = [a <= FIG8_MM and b <= FIG8_MM for a, b in zip(e, h, strict=True)]
        out.append(
            Verdict(
                "fig8-default",
                classify(oks, n, deviation=True),
                f"Fig. 8 with the {d['init']} start and the {d['method']} search (rho "
                f"{d['latent_dim']}, {d['iterations']} iterations, "
                f"{G['default_tuned']['rollouts_per_target'][0]:.0f} rollouts per target): "
                f"{_span(e)} mm {_k_of_n(oks, seeds)}, held-out targets {_span(h)} mm; paper "
                f"{FIG8_MM} ± 0.67 mm.",
                f"Fig. 8 from the {d['init']} start with the {d['method']} search "
                f"({_span(e)} mm per seed against {FIG8_MM})",
            )
        )
    for start, key, how in (
        ("paper", "fig11_paper", "as in the paper (mean start, whole plane)"),
        ("library", "fig11_library", "from the library start, in the box"),
    ):
        if key not in G:
            continue
        per = {b: v if isinstance(v, list) else [v] for b, v in G[key].items()}
        dev = start == "library"
        oks8 = [x < LONG_MM for x in per["all"]]
        short8 = (
            "Fig. 11 from the library start, 8 learned states"
            if dev
            else "Fig. 11 from the paper's mean start"
        )
        short4 = (
            "Fig. 11 from the library start, 4 learned states"
            if dev
            else "Fig. 11 from the paper's mean start"
        )
        out.append(
            Verdict(
                f"fig11-8-{start}",
                classify(oks8, n, deviation=dev),
                f"Fig. 11 {how}, latent space of the 8 learned states, {long_it} iterations: "
                f"{_span(per['all'])} mm {_k_of_n(oks8, seeds)}; paper below {LONG_MM:g} mm.",
                short8,
            )
        )
        a, b = per["A,C,E,G"], per["B,D,F,H"]
        oks4 = [x < LONG_MM and y < LONG_MM for x, y in zip(a, b, strict=True)]
        out.append(
            Verdict(
                f"fig11-4-{start}",
                classify(oks4, n, deviation=dev),
                f"Fig. 11 {how}, latent spaces of 4 learned states: A, C, E, G {_span(a)} mm, "
                f"B, D, F, H {_span(b)} mm {_k_of_n(oks4, seeds)}; paper below {LONG_MM:g} mm.",
                short4,
            )
        )
    return out


def _fault_tolerance_verdicts(F: dict, seeds: list[int]) -> list[Verdict]:
    """Fig. 12: the trend (no number in the paper) and the project's mark rho <= -0.8."""
    out = []
    label = {"linearized": "the paper's Gramian", "trajectory": "the Gramian along the reaches"}
    n_sets = _n_sets()
    rho_by_seed = {}
    for g in ("linearized", "trajectory"):
        if g not in F:
            continue
        own = F[g].get("spearman_rho_by_training_seed")  # a run that analysed every seed
        by_seed = {int(s): list(_norms(v).values()) for s, v in (own or {}).items()}
        by_seed.setdefault(int(F[g]["training_seed"]), list(_norms(F[g]["spearman_rho"]).values()))
        rho_by_seed[g] = by_seed
        rho = [r for v in by_seed.values() for r in v]
        falls = all(r < 0 for r in rho)
        grows = bool(F[g]["grows_with_norm"])
        dev = F[g].get("mean_deviation_mm")
        moves = ""
        if dev:
            d = _norms(dev)
            lo, hi = min(d), max(d)
            moves = (
                f", and grows with the noise norm ({d[lo]:.1f} mm at norm {lo:g} to {d[hi]:.1f} "
                f"mm at {hi:g}, mean over the {n_sets} sets)"
            )
        p = max(_spearman_p(r, n_sets) for r in rho)
        tested = sorted(by_seed)
        seeds_txt = _seeds_note(len(tested), seeds) if len(tested) < len(seeds) else "per seed"
        text = (
            f"Fig. 12 with {label[g]}"
            + (" (a deviation)" if g == "trajectory" else "")
            + f": the hand deviation falls with the eigenvector set (Spearman ρ "
            f"{_rho_span(rho)} at every noise norm, p ≤ {p:.1g}, {seeds_txt}){moves}; the paper "
            "shows the trend without a number."
        )
        out.append(
            Verdict(
                f"fig12-{'paper' if g == 'linearized' else 'reaches'}",
                "trend" if falls and grows else "not",
                text,
                "Fig. 12" if g == "linearized" else "",
            )
        )
    if rho_by_seed:
        parts = []
        for g in ("trajectory", "linearized"):
            if g not in rho_by_seed:
                continue
            by_seed = rho_by_seed[g]
            rho = [r for v in by_seed.values() for r in v]
            note = f" ({_seeds_note(len(by_seed), seeds)})" if len(by_seed) < len(seeds) else ""
            parts.append(f"{label[g]} {_rho_span(rho)}{note}")
        best = rho_by_seed.get("trajectory") or next(iter(rho_by_seed.values()))
        ok = len(best) >= len(seeds) and all(r <= RHO_MARK for v in best.values() for r in v)
        out.append(
            Verdict(
                "goal-spearman",
                "met" if ok else "unmet",
                f"Fig. 12, a clear trend: Spearman ρ ≤ {RHO_MARK} at every noise norm on every "
                f"seed: {'; '.join(parts)}.",
            )
        )
    return out


def _default_search_goal(G: dict, seeds: list[int]) -> Verdict:
    """The default search against the project's goal (not in the paper)."""
    d = G["defaults"]
    t, h = G["default_tuned"], G["default_heldout"]
    e, eh = t["per_seed_mm"], h["per_seed_mm"]

    def ok(v):
        return float(np.mean(v)) <= DEFAULT_GOAL_MM and _every(v, lambda x: x <= DEFAULT_SEED_MM)

    return Verdict(
        "default-search",
        "met" if len(e) >= len(seeds) and ok(e) and ok(eh) else "unmet",
        f"The default search ({d['init']} start, {d['method']} search, rho {d['latent_dim']}, "
        f"{d['iterations']} iterations), the {G['n_targets']} new targets of Fig. 8: mean "
        f"{_mm(t['mean_error_mm'])} mm ({_span(e)} {_seeds_note(len(e), seeds)}); held-out "
        f"targets mean {_mm(h['mean_error_mm'])} mm ({_span(eh)}); goal ≤ {DEFAULT_GOAL_MM} mm "
        f"mean with every seed ≤ {DEFAULT_SEED_MM} mm, on both target sets.",
    )


def _human_like_goals(H: dict, seeds: list[int]) -> list[Verdict]:
    """Human-like reaches against the project's goals (``H["goals"]``, not in the paper)."""
    g = H["goals"]
    runs, new = _by_seed(H["human"]), _by_seed(H["human_new_targets"])

    def per(rs, key, f):
        return ", ".join(format(r[key], f) for r in rs)

    ok = len(runs) >= len(seeds) and all(
        r["mean_linearity"] <= g["mean_linearity"]
        and r["mean_speed_profile_r2"] >= g["mean_speed_profile_r2"]
        and r["single_peak"] >= g["single_peak"]
        and r["mean_error_mm"] <= g["mean_error_mm"]
        and r["mean_final_speed_mps"] <= g["mean_final_speed_mps"]
        for r in runs
    )
    ok_new = len(new) >= len(seeds) and all(
        r["mean_linearity"] <= g["new_linearity"]
        and r["mean_speed_profile_r2"] >= g["new_r2"]
        and r["mean_error_mm"] <= g["new_error_mm"]
        for r in new
    )
    return [
        Verdict(
            "human-like",
            "met" if ok else "unmet",
            f"Human-like reaches to A-H, trained with the trajectory costs "
            f"({_seeds_note(len(runs), seeds)}): linearity {per(runs, 'mean_linearity', '.3f')}, "
            f"speed-profile R² {per(runs, 'mean_speed_profile_r2', '.2f')}, "
            f"{per(runs, 'single_peak', 'd')} of 8 single-peaked, "
            f"{per(runs, 'mean_error_mm', '.2f')} mm, final speed "
            f"{per(runs, 'mean_final_speed_mps', '.3f')} m/s; goals ≤ {g['mean_linearity']}, "
            f"≥ {g['mean_speed_profile_r2']}, {g['single_peak']} of 8, ≤ {g['mean_error_mm']} mm, "
            f"≤ {g['mean_final_speed_mps']} m/s.",
        ),
        Verdict(
            "human-like-new",
            "met" if ok_new else "unmet",
            f"The same on new targets after the search ({_seeds_note(len(new), seeds)}): "
            f"linearity {per(new, 'mean_linearity', '.3f')}, R² "
            f"{per(new, 'mean_speed_profile_r2', '.2f')}, {per(new, 'mean_error_mm', '.2f')} mm; "
            f"goals ≤ {g['new_linearity']}, ≥ {g['new_r2']}, ≤ {g['new_error_mm']} mm.",
        ),
    ]


# ---------------------------------------------------------------------------- notes, conditions
def robustness_notes(summary: dict, others: list[dict]) -> list[str]:
    """What runs of other code or on other machines measured, each with its commit.

    They decide no verdict: the same seed gives other numbers on another CPU (training is
    chaotic), and older code measured some things differently.
    """
    notes = []
    F = summary["results"].get("fault_tolerance", {})
    norm_max = None
    if "trajectory" in F:
        norm_max = max(_norms(F["trajectory"]["spearman_rho"]))
    for o in others:
        parts = []
        if "learning_mean_error_mm_per_seed" in o:
            parts.append(f"Fig. 4 {_span(o['learning_mean_error_mm_per_seed'])} mm per seed")
        if "paper_bounded_mean_error_mm" in o:
            parts.append(
                "Fig. 8 with the paper's pipeline in the box "
                f"{_mm(o['paper_bounded_mean_error_mm'])} mm mean"
            )
        for g, what in (("linearized", "the paper's Gramian"), ("trajectory", "along the reaches")):
            rho = _norms(o.get("spearman_rho", {}).get(g, {}))
            if rho:
                norm = norm_max if norm_max in rho else max(rho)
                parts.append(f"Fig. 12 {what} ρ {rho[norm]:.2f} at noise norm {norm:g}")
        by_seed = o.get("spearman_rho_by_training_seed", {})
        for g, what in (("linearized", "the paper's Gramian"), ("trajectory", "along the reaches")):
            rho = [r for d in by_seed.values() for r in d.get(g, {}).values()]
            if rho:
                ss = ", ".join(sorted(by_seed, key=int))
                parts.append(f"Fig. 12 {what}, seeds {ss}: Spearman ρ {_rho_span(rho)}")
        if parts:
            notes.append(f"{o['label'][:1].upper()}{o['label'][1:]}{_code(o)}: {'; '.join(parts)}.")
    return notes


def conditions(summary: dict, links: dict) -> str:
    """The one sentence on the conditions every result rests on."""
    fl = summary["results"].get("floor", {})
    t2 = [v["mean_error_mm"] for v in fl.values() if v["init"] == "table2"]
    df = [v["mean_error_mm"] for v in fl.values() if v["init"] == "default"]
    t2_seeds = sorted({v["seed"] for v in fl.values() if v["init"] == "table2"})
    floor = (
        f" (with Table II as written the best initial states reach A-H only to {_span(t2)} mm, "
        f"seed {', '.join(map(str, t2_seeds))}; the default to {_floor_span(df)} mm)"
        if t2 and df
        else ""
    )
    return (
        "Every result below rests on two documented deviations "
        f"([deviations]({links['dev']})): the execution network's default initialization, "
        f"`ExecutionInit.default()`{floor}, and the batched node-perturbation rule, "
        "`NodePerturbationConfig.default()` (antithetic noise inside dt/τ, a noise-free "
        "baseline, an Adam step), in place of eqs. (12)-(17) as written."
    )


# ---------------------------------------------------------------------------- blocks
def _links(flavor: str) -> dict:
    base = "docs/" if flavor == "readme" else ""
    pages = {"dev": "deviations.md", "res": "results.md", "gen": "experiments/generalization.md"}
    return {k: base + v for k, v in pages.items()}


SECTIONS = (
    ("reproduced", "Reproduced", "the paper's mark met on every seed"),
    ("deviation", "Reproduced with a documented deviation", "the same, under a named deviation"),
    ("trend", "Trend reproduced; the paper gives no number", ""),
    ("partly", "Partly, or too few seeds", "the mark met on some seeds, or fewer seeds run"),
    ("not", "Not reproduced", "the paper's mark missed on every seed run"),
)


def _head(summary: dict, L: dict) -> str:
    seeds = summary["settings"]["seeds"]
    return (
        f"From the {'quick' if summary.get('quick') else 'full'} reproduction with the current "
        f"code ([results]({L['res']}): seeds {', '.join(map(str, seeds))}, "
        f"{_minutes(summary['wall_time_s'])} min on {summary['machine']}). A claim of the paper "
        "counts on every seed of this run; runs of older code or on other machines are "
        "robustness notes, not verdicts."
    )


def verdict_summary(summary: dict, others: list[dict], flavor: str) -> str:
    """Five lines, one per class of the paper's claims, and one on the project's goals."""
    vs = verdicts(summary, others)
    lines = []
    for status, title, _ in SECTIONS:
        items = list(dict.fromkeys(v.short for v in vs if v.status == status and v.short))
        if not items and status == "partly":
            continue
        lines.append(f"- **{title}**: {'; '.join(items) if items else 'none'}.")
    goals = [v for v in vs if v.status in GOALS]
    if goals:
        met = sum(v.status == "met" for v in goals)
        lines.append(f"- **The project's own goals** beyond the paper: {met} of {len(goals)} met.")
    return "\n".join(lines)


def verdict_block(summary: dict, others: list[dict], flavor: str) -> str:
    """The box of README (``flavor="readme"``) or of a docs page (``"docs"``)."""
    vs = verdicts(summary, others)
    L = _links(flavor)
    lines = [_head(summary, L), "", conditions(summary, L), ""]
    for status, title, _ in SECTIONS:
        items = [v for v in vs if v.status == status]
        if not items:
            continue
        lines += [f"**{title}**", ""]
        lines += [f"- {v.text.replace('{gen}', L['gen'])}" for v in items]
        lines.append("")
    goals = [v for v in vs if v.status in GOALS]
    if goals:
        tag = {"met": "**met**: ", "unmet": "**not met**: "}
        lines += ["**The project's own goals, beyond the paper**", ""]
        lines += [f"- {tag[v.status]}{v.text}" for v in goals]
        lines.append("")
    notes = robustness_notes(summary, others)
    if notes:
        lines += ["**Robustness notes** (older code or another machine; no verdict)", ""]
        lines += [f"- {x}" for x in notes]
        lines.append("")
    lines.pop()
    if flavor == "readme":
        return "\n".join("> " + x if x else ">" for x in lines)
    return '!!! abstract "What is reproduced"\n\n' + "\n".join(
        "    " + x if x else "" for x in lines
    )
