"""The verdict box of README.md and docs/index.md: the paper's claims and the project's goals."""

from __future__ import annotations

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
    _rho_span,
    _seeds_note,
    _span,
)


@dataclass
class Verdict:
    """One claim as measured.

    ``status``: for the paper's claims "reproduced", "not", "deviation" (holds only with a
    documented deviation) or "none" (no mark in the paper); for the project's own goals beyond
    the paper "met" or "unmet".
    """

    key: str
    status: str
    text: str


def verdicts(summary: dict, others: list[dict]) -> list[Verdict]:
    """The paper's claims and the project's goals, each with its numbers and its verdict.

    A claim is "reproduced" when every seed meets the paper's mark, in this run, in the extra
    seeds of ``others`` (kind "seeds", merged into the per-seed numbers) and on the other
    machines of ``others`` (kind "machine"; a mean above the mark counts as failing: some seed
    is above it). A claim measured on fewer seeds than the run has is not reproduced. What holds
    only with a documented deviation is "deviation" when it meets the mark in the same way, else
    "not". The project's goals (not in the paper) are "met" on the same rule, else "unmet".
    """
    R = summary["results"]
    seeds = list(summary["settings"]["seeds"])
    machines = [o for o in others if o.get("kind") == "machine"]
    extra = [o for o in others if o.get("kind") == "seeds"]
    out: list[Verdict] = []

    def on_machines(key, fmt, ok):
        """(", X on a second VM" text, [ok, ...]) over the other machines that measured ``key``."""
        texts, oks = [], []
        for o in machines:
            if key in o:
                texts.append(f"{fmt(o[key])} on {o['label']}{_code(o)}")
                oks.append(ok(o[key]))
        return "".join(", " + t for t in texts), oks

    def verdict(key, ok, text, yes="reproduced", no="not"):
        out.append(Verdict(key, yes if ok else no, text))

    if "learning" in R:
        e = R["learning"]["mean_error_mm_per_seed"]
        t, oks = on_machines(
            "learning_mean_error_mm_per_seed", _span, lambda v: _every(v, lambda x: x <= FIG4_MM)
        )
        verdict(
            "fig4",
            _every(e, lambda x: x <= FIG4_MM) and all(oks),
            f"Fig. 4, the eight targets learned: {_span(e)} mm per seed{t}; paper "
            f"{FIG4_MM:.2f} ± 0.83 mm.",
        )
    if "compare" in R:
        ok = bool(R["compare"].get("two_faster_every_seed"))
        verdict(
            "fig7",
            ok,
            "Fig. 7: two networks learn faster than one"
            + (", on every seed." if ok else " on some seeds only."),
        )
    G = R.get("generalization")
    if G:
        _generalization_verdicts(G, seeds, on_machines, verdict)
    F = R.get("fault_tolerance")
    for g in ("linearized", "trajectory"):
        if not F or g not in F:
            continue
        rho = list(F[g]["spearman_rho"].values())
        here = [F[g]["training_seed"]]
        from_others = []
        own = F[g].get("spearman_rho_by_training_seed")  # a run that analysed every seed
        sources = (
            [{"spearman_rho_by_training_seed": {k: {g: v} for k, v in own.items()}}]
            if own
            else extra
        )
        for o in sources:
            for s, d in o.get("spearman_rho_by_training_seed", {}).items():
                if g in d and int(s) not in here + from_others:
                    rho += list(d[g].values())
                    (from_others if "code" in o else here).append(int(s))
        n_seeds = len(here) + len(from_others)
        ok = _every(rho, lambda x: x <= RHO_MARK) and F[g]["grows_with_norm"]
        texts, oks = [], []
        for o in machines:
            for norm, v in o.get("spearman_rho", {}).get(g, {}).items():
                texts.append(f"{v:.2f} at noise norm {float(norm):g} on {o['label']}{_code(o)}")
                oks.append(v <= RHO_MARK)
        seeds_txt = "seed " + ", ".join(map(str, here))
        if from_others:
            codes = sorted({o["code"] for o in extra if "code" in o})
            seeds_txt += f"; seeds {', '.join(map(str, from_others))} by {', '.join(codes)}"
        ok = ok and n_seeds >= len(seeds)
        rho_txt = f"Spearman ρ {_rho_span(rho)} ({seeds_txt}, every noise norm)"
        if g == "linearized":
            verdict(
                "fig12-paper",
                ok and all(oks),
                f"Fig. 12 with the paper's Gramian: {rho_txt}; the mark used here, as the paper "
                f"gives no number, is ρ ≤ {RHO_MARK} at every norm.",
            )
        else:
            robust = ok and all(oks)
            verdict(
                "fig12-reaches",
                robust,
                f"Fig. 12 with the Gramian linearized along the reaches: {rho_txt}"
                + (f", {', '.join(texts)}" if texts else "")
                + f"; mark ρ ≤ {RHO_MARK} at every norm.",
                yes="deviation",
            )
    fl = R.get("floor")
    if fl:
        t2 = [v["mean_error_mm"] for v in fl.values() if v["init"] == "table2"]
        df = [v["mean_error_mm"] for v in fl.values() if v["init"] == "default"]
        t2_seeds = sorted({v["seed"] for v in fl.values() if v["init"] == "table2"})
        out.append(
            Verdict(
                "execution-network",
                "deviation",
                f"The execution network: with Table II as written, the best initial states reach "
                f"A-H only to {_span(t2)} mm (seed {', '.join(map(str, t2_seeds))}); "
                f"`ExecutionInit.default()` to {_floor_span(df)} mm. Every result above uses the "
                "default.",
            )
        )
    out.append(
        Verdict(
            "learning-rule",
            "deviation",
            "The learning rule: `NodePerturbationConfig.default()` (batched, antithetic noise "
            "inside dt/τ, a noise-free baseline, an Adam step) in place of eqs. (12)-(17) as "
            "written (`NodePerturbationConfig.paper()`).",
        )
    )
    U = R.get("untrained_targets")
    if U:
        out.append(
            Verdict(
                "fig6",
                "none",
                f"Fig. 6, {U['n_targets']} untrained targets on the circle: "
                f"{_mm(U['mean_error_mm'])} ± {_mm(U['std_error_mm'])} mm.",
            )
        )
    if G:
        _default_search_verdict(G, seeds, verdict)
    B = R.get("bptt")
    if B:
        b = [m["final_error_mm"] for m in B["runs"]["BPTT"]]
        n = [m["final_error_mm"] for m in B["runs"]["node perturbation"]]
        ratio = B.get("ratio", {}).get("first_1mm_episode")
        verdict(
            "bptt",
            len(b) >= len(seeds) and _every(b, lambda x: x <= BPTT_GOAL_MM),
            f"BPTT, the same network trained by gradients "
            f"({B['runs']['BPTT'][0]['episodes']} episodes): {_span(b)} mm "
            f"{_seeds_note(len(b), seeds)}, node perturbation {_span(n)} mm"
            + (
                ""
                if ratio is None
                else f"; episodes to 1 mm, median BPTT / node perturbation {ratio:.3f}"
            )  # fmt: skip
            + f"; goal ≤ {BPTT_GOAL_MM} mm on every seed.",
            yes="met",
            no="unmet",
        )
    H = R.get("human_like")
    if H:
        _human_like_verdicts(H, seeds, verdict)
    return out


def _generalization_verdicts(G: dict, seeds: list[int], on_machines, verdict) -> None:
    """Figs. 8, 10 and 11: the paper's pipeline as written, and in the box / from the library."""
    it, long_it, nt = G["iterations"], G["long_iterations"], G["n_targets"]
    ok = bool(G.get("idw_faster"))
    n = len(G["seeds"])
    verdict(
        "fig10",
        ok and n >= len(seeds),
        "Fig. 10: the inverse-distance start leads random starts in iterations 1-5"
        + (
            f", {_seeds_note(n, seeds).replace('per seed', 'on every seed')}."
            if ok
            else ", not on every seed and iteration."
        ),  # fmt: skip
    )

    def fig8(key, what):
        t, h = G[f"{key}_tuned"], G[f"{key}_heldout"]
        e = t["per_seed_mm"]
        return e, (
            f"Fig. 8, {what}, {nt} new targets after {it} iterations: {_span(e)} mm "
            f"{_seeds_note(len(e), seeds)} (held-out targets {_span(h['per_seed_mm'])})"
        )

    e, text = fig8("paper", "the paper's pipeline (eqs. 22-23, CMA-ES, rho 2, whole plane)")
    verdict(
        "fig8",
        len(e) >= len(seeds) and _every(e, lambda x: x <= FIG8_MM),
        f"{text}; paper {FIG8_MM} ± 0.67 mm.",
    )
    e, text = fig8("paper_bounded", "the same in the box of the learned states")
    t, oks = on_machines(
        "paper_bounded_mean_error_mm", lambda v: f"{_mm(v)} mm mean", lambda v: v <= FIG8_MM
    )
    verdict(
        "fig8-box",
        len(e) >= len(seeds) and _every(e, lambda x: x <= FIG8_MM) and all(oks),
        f"{text}{t}; paper {FIG8_MM} ± 0.67 mm.",
        yes="deviation",
    )
    for start, key, how in (
        ("paper", "fig11_paper", "as in the paper (mean start, whole plane)"),
        ("library", "fig11_library", "from the library start, in the box"),
    ):
        if key not in G:
            continue
        per = {b: v if isinstance(v, list) else [v] for b, v in G[key].items()}
        n = min(len(v) for v in per.values())
        yes = "reproduced" if start == "paper" else "deviation"
        e8 = per["all"]
        verdict(
            f"fig11-8-{start}",
            n >= len(seeds) and _every(e8, lambda x: x < LONG_MM),
            f"Fig. 11 {how}, latent space of the 8 learned states, {long_it} iterations: "
            f"{_span(e8)} mm {_seeds_note(n, seeds)}; paper below {LONG_MM:g} mm.",
            yes=yes,
        )
        four = [per["A,C,E,G"], per["B,D,F,H"]]
        verdict(
            f"fig11-4-{start}",
            n >= len(seeds) and all(_every(v, lambda x: x < LONG_MM) for v in four),
            f"Fig. 11 {how}, latent spaces of 4 learned states: A, C, E, G {_span(four[0])} mm, "
            f"B, D, F, H {_span(four[1])} mm {_seeds_note(n, seeds)}; paper below {LONG_MM:g} mm.",
            yes=yes,
        )


def _default_search_verdict(G: dict, seeds: list[int], verdict) -> None:
    """The default search against the project's goal (not in the paper)."""
    d = G["defaults"]
    t, h = G["default_tuned"], G["default_heldout"]
    e, eh = t["per_seed_mm"], h["per_seed_mm"]

    def ok(v):
        return float(np.mean(v)) <= DEFAULT_GOAL_MM and _every(v, lambda x: x <= DEFAULT_SEED_MM)

    verdict(
        "default-search",
        len(e) >= len(seeds) and ok(e) and ok(eh),
        f"The default search ({d['init']} start, {d['method']} search, rho {d['latent_dim']}, "
        f"{d['iterations']} iterations, {t['rollouts_per_target'][0]:.0f} rollouts per target), "
        f"the {G['n_targets']} new targets of Fig. 8: {_span(e)} mm {_seeds_note(len(e), seeds)}, "
        f"mean {_mm(t['mean_error_mm'])} mm; held-out targets {_span(eh)} mm, mean "
        f"{_mm(h['mean_error_mm'])} mm; goal ≤ {DEFAULT_GOAL_MM} mm mean with every seed ≤ "
        f"{DEFAULT_SEED_MM} mm, on both target sets.",
        yes="met",
        no="unmet",
    )


def _human_like_verdicts(H: dict, seeds: list[int], verdict) -> None:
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
    verdict(
        "human-like",
        ok,
        f"Human-like reaches to A-H, trained with the trajectory costs "
        f"({_seeds_note(len(runs), seeds)}): linearity {per(runs, 'mean_linearity', '.3f')}, "
        f"speed-profile R² {per(runs, 'mean_speed_profile_r2', '.2f')}, "
        f"{per(runs, 'single_peak', 'd')} of 8 single-peaked, "
        f"{per(runs, 'mean_error_mm', '.2f')} mm, final speed "
        f"{per(runs, 'mean_final_speed_mps', '.3f')} m/s; goals ≤ {g['mean_linearity']}, "
        f"≥ {g['mean_speed_profile_r2']}, {g['single_peak']} of 8, ≤ {g['mean_error_mm']} mm, "
        f"≤ {g['mean_final_speed_mps']} m/s.",
        yes="met",
        no="unmet",
    )
    ok = len(new) >= len(seeds) and all(
        r["mean_linearity"] <= g["new_linearity"]
        and r["mean_speed_profile_r2"] >= g["new_r2"]
        and r["mean_error_mm"] <= g["new_error_mm"]
        for r in new
    )
    verdict(
        "human-like-new",
        ok,
        f"The same on new targets after the search ({_seeds_note(len(new), seeds)}): linearity "
        f"{per(new, 'mean_linearity', '.3f')}, R² {per(new, 'mean_speed_profile_r2', '.2f')}, "
        f"{per(new, 'mean_error_mm', '.2f')} mm; goals ≤ {g['new_linearity']}, ≥ {g['new_r2']}, "
        f"≤ {g['new_error_mm']} mm.",
        yes="met",
        no="unmet",
    )


# ---------------------------------------------------------------------------- blocks
def _links(flavor: str) -> dict:
    base = "docs/" if flavor == "readme" else ""
    return {k: base + v for k, v in {"dev": "deviations.md", "res": "results.md"}.items()}


def verdict_block(summary: dict, others: list[dict], flavor: str) -> str:
    """The box at the top of README (``flavor="readme"``) or of a docs page (``"docs"``)."""
    vs = verdicts(summary, others)
    L = _links(flavor)
    seeds = summary["settings"]["seeds"]
    machines = [f"{o['label']}{_code(o)}" for o in others if o.get("kind") == "machine"]
    head = (
        f"From the {'quick' if summary.get('quick') else 'full'} reproduction "
        f"([results]({L['res']}): seeds "
        f"{', '.join(map(str, seeds))}, {_minutes(summary['wall_time_s'])} min on "
        f"{summary['machine']})"
        + (f" and {' and '.join(machines)}" if machines else "")
        + ". A claim counts as reproduced when every seed meets the paper's mark on every "
        "machine; a goal counts as met on the same rule."
    )
    sections = [
        ("Reproduced", ("reproduced",)),
        ("Not reproduced", ("not",)),
        (f"Holds only with a documented deviation ([deviations]({L['dev']}))", ("deviation",)),
        ("No mark in the paper", ("none",)),
        ("Beyond the paper: the project's own goals", ("met", "unmet")),
    ]
    tag = {"met": "**met**: ", "unmet": "**not met**: "}
    lines = [head, ""]
    for title, sts in sections:
        items = [v for v in vs if v.status in sts]
        if not items:
            continue
        lines += [f"**{title}**", ""]
        lines += [f"- {tag.get(v.status, '')}{v.text}" for v in items]
        lines.append("")
    lines.pop()
    if flavor == "readme":
        return "\n".join("> " + x if x else ">" for x in lines)
    return '!!! abstract "What is reproduced"\n\n' + "\n".join(
        "    " + x if x else "" for x in lines
    )
