"""Write the reproduction's numbers into the docs from one source: a ``neuromotor reproduce`` run.

    python scripts/results_page.py RUN_DIR     # a new run: every file below
    python scripts/results_page.py             # the pages again, from docs/data/ (no run needed)
    python scripts/results_page.py --check     # exit 1 if a page differs from what docs/data/ gives

With RUN_DIR it writes:

- ``docs/data/reproduction.json``: the run's ``summary.json`` (plus what the pages need from the
  run's folders, e.g. per-seed verdicts), the one source of every number below;
- ``docs/results.md`` and ``docs/figures/results/``: the summary table, the spread over machines
  and every figure with its caption, in the paper's order.

With or without RUN_DIR it rewrites, between ``<!-- generated:NAME -->`` and
``<!-- /generated:NAME -->`` markers, the blocks of the pages of ``PAGES``: ``verdicts`` (what is
reproduced, what is not, what holds only with a deviation, what has no mark in the paper, and
the project's own goals beyond it), ``machines`` (this run beside the runs of
``docs/data/other_runs.json``), ``fault-tolerance``, ``rho-table`` and
``generalization-results`` (docs/experiments/generalization.md), ``human-floor``
(docs/human_like.md) and inline values such as ``reproduction-minutes`` or ``plane-price``.
``docs/data/other_runs.json`` holds results measured elsewhere (a
second machine, more seeds): a verdict is "reproduced" only when every seed of every run meets
the paper's mark, so a "yes" that flips on another machine is not a yes.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's neuromotor (eq. (32)'s weights, the measures table)
DATA = ROOT / "docs" / "data" / "reproduction.json"
OTHERS = ROOT / "docs" / "data" / "other_runs.json"
PAGES = {
    "README.md": "readme",
    "docs/index.md": "docs",
    "docs/howto.md": "docs",
    "docs/experiments/fault_tolerance.md": "docs",
    "docs/experiments/generalization.md": "docs",
    "docs/human_like.md": "docs",
}
_BLOCK = re.compile(r"(<!-- generated:([\w-]+) -->)(.*?)(<!-- /generated:\2 -->)", re.S)

FIG8_MM, LONG_MM, FIG4_MM, RHO_MARK = 0.75, 1.0, 1.60, -0.8
DEFAULT_GOAL_MM, DEFAULT_SEED_MM = 0.6, 0.8  # the project's goal for the default search
BPTT_GOAL_MM = 1.0  # the project's goal for BPTT's final error, every seed
BASES = (("all", "8 learned states"), ("A,C,E,G", "A, C, E, G"), ("B,D,F,H", "B, D, F, H"))


# ---------------------------------------------------------------------------- reading a run
def load_run(run_dir: Path) -> dict:
    """A run's ``summary.json``, with what the pages need from the run's folders added.

    Added to ``results["generalization"]``: per target set, the mean final speed of the plane's
    optimum per seed (``plane_{set}["optimum_mean_final_speed_mps"]``, from each seed's
    ``generalization/seed{s}/study.json``) and eq. (32)'s weights (``eq32_gamma``), from which
    the pages price that speed in mm of position error.
    """
    summary = json.loads((run_dir / "summary.json").read_text())
    g = summary["results"].get("generalization")
    if g is not None:
        for name, speeds in _plane_speeds(run_dir, g).items():
            g[f"plane_{name}"]["optimum_mean_final_speed_mps"] = speeds
        g.setdefault("eq32_gamma", _eq32_gamma())
    return summary


def _plane_speeds(run_dir: Path, g: dict) -> dict[str, list[float]]:
    """Per target set, per seed: the mean final speed of the plane's optimum, m/s.

    The optimum of a target is the rho-2 search with the lowest loss (``plane_optimum``'s
    ``source`` indexes library + CMA-ES, the gradient search, and on the tuned set Fig. 11's
    library search of the 8 states, the order of ``experiments.generalization``).
    """
    out: dict[str, list[float]] = {}
    for name in ("tuned", "heldout"):
        keys = [f"library_cmaes/{name}", f"gradient_rho2/{name}"]
        keys += ["fig11_library/all"] if name == "tuned" else []
        speeds = []
        for s in g["seeds"]:
            path = run_dir / "generalization" / f"seed{s}" / "study.json"
            if not path.exists():
                return {}
            study = json.loads(path.read_text())
            src = study["plane_optimum"][name]["source"]
            v = [study["searches"][keys[k]]["final_speed_mps"][i] for i, k in enumerate(src)]
            speeds.append(float(np.mean(v)))
        out[name] = speeds
    return out


def _eq32_gamma() -> dict[str, float]:
    """Eq. (32)'s weights of the default task, as the code has them."""
    import dataclasses

    from neuromotor.task import CenterOutTask

    f = {x.name: x.default for x in dataclasses.fields(CenterOutTask)}
    return {"gamma1": float(f["gamma1"]), "gamma2_s2": float(f["gamma2_s2"])}


def load_data(path: Path = DATA) -> dict:
    return json.loads(path.read_text())


def load_others(path: Path = OTHERS, summary: dict | None = None) -> list[dict]:
    """The runs of ``other_runs.json`` that apply to ``summary``'s settings (all if None)."""
    runs = json.loads(path.read_text())["runs"] if path.exists() else []
    if summary is None:
        return runs
    s = summary["settings"]
    key = {
        "seeds": list(s["seeds"]),
        "episodes": s["learning"]["episodes"],
        "quick": bool(summary.get("quick")),
    }
    return [r for r in runs if r.get("applies_to", key) == key]


# ---------------------------------------------------------------------------- formatting
def _mm(v: float) -> str:
    """A distance in mm with 2 significant figures below 10, else 3 (``0.46``, ``3.5``, ``191``)."""
    if v >= 100:
        return f"{v:.0f}"
    if v >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def _span(values) -> str:
    lo, hi = min(values), max(values)
    return _mm(lo) if _mm(lo) == _mm(hi) else f"{_mm(lo)}-{_mm(hi)}"


def _rho_span(values) -> str:
    lo, hi = min(values), max(values)
    return f"{hi:.2f}" if f"{lo:.2f}" == f"{hi:.2f}" else f"{hi:.2f} to {lo:.2f}"


def _norms(d: dict) -> dict[float, float]:
    """A dict keyed by noise norm ("1", "1.0" or 1.0) keyed by float."""
    return {float(k): v for k, v in d.items()}


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f}"


# ---------------------------------------------------------------------------- verdicts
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


def _code(o: dict) -> str:
    """The code another run names, as " (commit ...)", or ""."""
    return f" ({o['code']})" if o.get("code") else ""


def _every(values, ok) -> bool:
    return all(ok(v) for v in values)


def _seeds_note(n: int, seeds: list[int]) -> str:
    """The words "per seed" when ``n`` seeds cover the run's, else "seed 0 only"."""
    return "per seed" if n >= len(seeds) else f"seed {seeds[0]} only"


def _by_seed(d: dict) -> list[dict]:
    """The values of a dict keyed by seed ("0" or 0), in seed order."""
    return [d[k] for k in sorted(d, key=int)]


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


def _floor_span(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.4f}" if f"{lo:.4f}" == f"{hi:.4f}" else f"{lo:.4f}-{hi:.4f}"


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


def _per_seed(v) -> str:
    return " / ".join(_mm(x) for x in v)


def _mean_pm(m, s) -> str:
    return f"{_mm(m)} ± {_mm(s)} mm"


def machines_table(summary: dict, others: list[dict]) -> str:
    """This run beside the other machines' runs of the same settings (the spread over machines).

    Another machine's cell shows only a number that today's code measures the same way ("-"
    otherwise); the note under the table says which code measured it.
    """
    R = summary["results"]
    cols = [o for o in others if o.get("kind") == "machine"]
    rows = []

    def row(label, here, key, fmt):
        rows.append([label, here] + [fmt(o) if key in o else "-" for o in cols])

    L, G, F = R.get("learning"), R.get("generalization"), R.get("fault_tolerance")
    if L:
        row(
            "motion learning, mm per seed",
            _per_seed(L["mean_error_mm_per_seed"]),
            "learning_mean_error_mm_per_seed",
            lambda o: _per_seed(o["learning_mean_error_mm_per_seed"]),
        )
    if R.get("bptt"):
        row(
            "BPTT, mm per seed",
            _per_seed([m["final_error_mm"] for m in R["bptt"]["runs"]["BPTT"]]),
            "bptt_final_error_mm_per_seed",
            lambda o: _per_seed(o["bptt_final_error_mm_per_seed"]),
        )
    if G:
        it, nt = G["iterations"], G["n_targets"]
        for key, label in (
            ("paper", f"Fig. 8, paper's pipeline, {it} iterations, {nt} new targets"),
            ("paper_bounded", "the same in the box"),
            ("default", "the default search"),
        ):
            t = G[f"{key}_tuned"]
            row(
                label,
                _mean_pm(t["mean_error_mm"], t["std_error_mm"]),
                f"{key}_mean_error_mm",
                lambda o, key=key: _mean_pm(o[f"{key}_mean_error_mm"], o[f"{key}_std_error_mm"]),
            )
    if F and "trajectory" in F:
        here = _norms(F["trajectory"]["spearman_rho"])
        norm = max(here)
        row(
            f"Fig. 12, reaches' Gramian, rho at norm {norm:g}",
            f"{here[norm]:.2f}",
            "spearman_rho",
            lambda o: (
                f"{_norms(o['spearman_rho']['trajectory'])[norm]:.2f}"
                if norm in _norms(o["spearman_rho"].get("trajectory", {}))
                else "-"
            ),
        )
    row(
        "total time",
        f"{_minutes(summary['wall_time_s'])} min",
        "wall_time_s",
        lambda o: f"{_minutes(o['wall_time_s'])} min",
    )
    head = ["", "this run"] + [o["label"] for o in cols]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    notes = [f"{o['label']}: {o['description']}." for o in cols]
    return "\n".join(out + [""] + notes)


def fault_tolerance_table(summary: dict, others: list[dict]) -> str:
    """Fig. 12 per training seed and Gramian: Spearman rho and mean deviation per noise norm."""
    F = summary["results"]["fault_tolerance"]
    label = {"linearized": "paper's (slope 0.8)", "trajectory": "along the reaches"}
    rows = {}  # (seed, gramian) -> (rho dict, deviation dict)
    for g in label:
        if g in F:
            dev = F[g].get("mean_deviation_mm")
            rows[(F[g]["training_seed"], g)] = (
                _norms(F[g]["spearman_rho"]),
                dev and _norms(dev),
                "",
            )
    for o in others:
        if o.get("kind") != "seeds":
            continue
        for s, d in o.get("spearman_rho_by_training_seed", {}).items():
            dev = o.get("mean_deviation_mm_by_training_seed", {}).get(s, {})
            for g in label:
                if g in d:
                    rows[(int(s), g)] = (_norms(d[g]), dev.get(g) and _norms(dev[g]), _code(o))
    norms = sorted({n for rho, _, _ in rows.values() for n in rho})
    head = " / ".join(f"{n:g}" for n in norms)
    out = [
        f"| training seed | Gramian | Spearman ρ at noise norm {head} | mean deviation over the "
        "25 sets, mm |",
        "|---|---|---|---|",
    ]
    for (seed, g), (rho, dev, code) in sorted(rows.items(), key=lambda kv: kv[0]):
        r = " / ".join(f"{rho[n]:.2f}" if n in rho else "-" for n in norms)
        v = " / ".join(f"{dev[n]:.1f}" if n in dev else "-" for n in norms) if dev else "-"
        out.append(f"| {seed}{code} | {label[g]} | {r} | {v} |")
    for o in others:
        if o.get("kind") == "machine" and "trajectory" in o.get("spearman_rho", {}):
            rho = _norms(o["spearman_rho"]["trajectory"])
            r = " / ".join(f"{rho[n]:.2f}" if n in rho else "-" for n in norms)
            out.append(f"| {o.get('spearman_training_seed', 0)}, {o['label']}{_code(o)} | "
                       f"{label['trajectory']} | {r} | - |")  # fmt: skip
    return "\n".join(out)


# ---------------------------------------------------------------------------- generalization
def _f(x: float) -> str:
    return f"{x:.2f}"


def _table(head: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(out + ["| " + " | ".join(r) + " |" for r in rows])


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


# ---------------------------------------------------------------------------- human-like
def human_floor(summary: dict) -> str:
    """The floor of the human-like task per seed, and the measures table of the human-like runs."""
    from neuromotor.experiments.human_like import measures_table

    H = summary["results"]["human_like"]
    rows = []
    for seed in sorted(H["floor"], key=int):
        fl = H["floor"][seed]
        s = fl["summary"]
        rows.append([
            str(seed), f"{s['mean_linearity']:.3f}", f"{s['mean_speed_profile_r2']:.2f}",
            f"{s['single_peak_reaches']} of {s['reaches']}", _f(s["mean_final_error_mm"]),
            f"{s['mean_final_speed_mps']:.3f}", f"{s['mean_movement_time_s']:.3f}",
            f"{fl['iterations']}", f"{fl['wall_time_s']:.0f}",
        ])  # fmt: skip
    head = ["seed", "linearity", "speed-profile R²", "single-peaked", "final error (mm)",
            "final speed (m/s)", "movement time (s)", "iterations", "time (s)"]  # fmt: skip
    q = " (a `--quick` run: its numbers only show that the pipeline runs)"
    return "\n".join([
        f"From the reproduction of [the results](results.md){q if summary.get('quick') else ''}, "
        "the floor of the human-like task, mean over A-H:",
        "",
        _table(head, rows),
        "",
        "The human-like runs beside the runs trained with eq. (32) alone (per seed where several):",
        "",
        measures_table(H).rstrip("\n"),
    ])  # fmt: skip


def values(summary: dict, others: list[dict]) -> dict[str, str]:
    """Inline numbers of the pages (``<!-- generated:NAME -->``), by name."""
    R = summary["results"]
    out = {"reproduction-minutes": _minutes(summary["wall_time_s"])}
    if "learning" in R:
        w = R["learning"]["wall_time_s"]
        out["train-minutes"] = "-".join(sorted({_minutes(min(w)), _minutes(max(w))}, key=float))
        e = R["learning"]["episodes"]
        out["train-episodes"] = f"{e[0]:,}".replace(",", " ")
        out["learning-error-span"] = _span(R["learning"]["mean_error_mm_per_seed"])
    out.update(generalization_values(summary))
    return out


def render_pages(summary: dict, others: list[dict]) -> dict[str, str]:
    """Each page of ``PAGES`` with its generated blocks filled in (pages without blocks omitted)."""
    vals = values(summary, others)
    out = {}
    for rel, flavor in PAGES.items():
        path = ROOT / rel
        if not path.exists():
            continue
        text = path.read_text()

        def fill(m, flavor=flavor, rel=rel):
            name = m[2]
            if name == "verdicts":
                body = "\n" + verdict_block(summary, others, flavor) + "\n"
            elif name == "machines":
                body = "\n" + machines_table(summary, others) + "\n"
            elif name == "fault-tolerance":
                body = "\n" + fault_tolerance_table(summary, others) + "\n"
            elif name == "rho-table":
                body = "\n" + rho_table(summary) + "\n"
            elif name == "generalization-results":
                body = "\n" + generalization_results(summary) + "\n"
            elif name == "human-floor":
                body = "\n" + human_floor(summary) + "\n"
            elif name in vals:
                body = vals[name]
            else:
                raise SystemExit(f"{rel}: unknown generated block {name!r}")
            return m[1] + body + m[4]

        new = _BLOCK.sub(fill, text)
        if _BLOCK.search(text):
            out[rel] = new
    return out


# ---------------------------------------------------------------------------- results.md
_SEEDS_IN = re.compile(r"\b(seeds?) (\d+(?:, \d+)*)(?=[;,)]|$)")


def only_note(setting: str, seeds: list[int]) -> str:
    """A row's setting with "seed 0 only" where it names fewer seeds than the run has."""

    def sub(m):
        got = [int(x) for x in m[2].split(", ")]
        if len(seeds) < 2 or not set(got) < set(seeds):
            return m[0]
        word = "seed" if len(got) == 1 else "seeds"
        return f"{word} {m[2]} only"

    return _SEEDS_IN.sub(sub, setting)


def results_page(summary: dict, others: list[dict], run: Path) -> str:
    """docs/results.md of a run (its figures copied to docs/figures/results/)."""
    dest = ROOT / "docs" / "figures" / "results"
    dest.mkdir(parents=True, exist_ok=True)
    for old in dest.glob("*.png"):
        old.unlink()
    for name in summary["figures"]:
        shutil.copyfile(run / "figures" / name, dest / name)
    mark = {True: "yes", False: "**no**", None: "-"}
    s = summary["settings"]
    lines = [
        "# Results",
        "",
        f"The numbers and figures of one {'quick' if summary.get('quick') else 'full'} "
        f"`neuromotor reproduce` run ({'--quick' if summary.get('quick') else 'default'} "
        f"settings: seeds {', '.join(map(str, s['seeds']))}, {s['learning']['episodes']} "
        "episodes per "
        f"main run), on {summary['machine']}, torch {summary['torch']}, one thread per run, "
        f"{summary['workers']} runs in parallel; total wall time "
        f"{_minutes(summary['wall_time_s'])} min. The experiment pages discuss them.",
        "",
        "| experiment | paper | measured | setting | meets the mark |",
        "|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        lines.append(
            f"| {row['experiment']} | {row['paper']} | {row['measured']} | "
            f"{only_note(row['setting'], s['seeds'])} | "
            f"{mark[row['meets']]} |"
        )
    lines += [
        "",
        "Errors are final hand-to-target distances, mean ± std over the targets and seeds. "
        "The mark is the paper's, or where the paper has none and the row gives goals, the "
        "project's. A yes needs every seed to meet the mark; a row measured on fewer seeds than "
        "the run has says so in its setting. Geometric means (of losses) are the exponential of "
        "the mean logarithm.",
        "",
        "## Same seed, same result: on one machine",
        "",
        "A run repeats bit for bit on the same machine, torch build and thread count. On another "
        "CPU the floating-point rounding differs, training is chaotic, and the same code and "
        "seeds give different numbers. The verdicts at the top of the README and of the home "
        "page count every run below; a run of older code shows only the numbers that today's "
        "code measures the same way (its note says which code).",
        "",
        machines_table(summary, others),
        "",
        "## Figures",
        "",
    ]
    captions = summary.get("figure_captions", {})
    for name in summary["figures"]:  # in the paper's order (reproduce sorts them)
        caption = captions.get(name, name.removesuffix(".png").replace("_", " "))
        lines += [f"![{caption}](figures/results/{name})", "", f"*{caption}*", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", nargs="?", type=Path, help="a neuromotor reproduce directory")
    ap.add_argument("--check", action="store_true", help="only check that the pages are current")
    args = ap.parse_args(argv)
    if args.run_dir is not None:
        summary = load_run(args.run_dir)
        others = load_others(summary=summary)
        if summary.get("quick"):
            print("note: a --quick run; its numbers show that the pipeline runs, not the paper's")
        DATA.parent.mkdir(parents=True, exist_ok=True)
        DATA.write_text(json.dumps(summary, indent=1) + "\n")
        (ROOT / "docs" / "results.md").write_text(results_page(summary, others, args.run_dir))
        print(f"wrote {DATA.relative_to(ROOT)}, docs/results.md, {len(summary['figures'])} figures")
    summary = load_data()
    others = load_others(summary=summary)
    stale = []
    for rel, text in render_pages(summary, others).items():
        if (ROOT / rel).read_text() != text:
            stale.append(rel)
            if not args.check:
                (ROOT / rel).write_text(text)
    if args.check:
        print("pages current" if not stale else f"stale: {', '.join(stale)}")
        return 1 if stale else 0
    print(f"rewrote {', '.join(stale) or 'nothing (pages current)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
