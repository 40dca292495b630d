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
``<!-- /generated:NAME -->`` markers, the blocks of README.md, docs/index.md and docs/howto.md:
``verdicts`` (what is reproduced, what is not, what holds only with a deviation), ``machines``
(this run beside the runs of ``docs/data/other_runs.json``) and inline values such as
``reproduction-minutes``. ``docs/data/other_runs.json`` holds results measured elsewhere (a
second machine, more seeds): a verdict is "reproduced" only when every seed of every run meets
the paper's mark, so a "yes" that flips on another machine is not a yes.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data" / "reproduction.json"
OTHERS = ROOT / "docs" / "data" / "other_runs.json"
PAGES = {
    "README.md": "readme",
    "docs/index.md": "docs",
    "docs/howto.md": "docs",
    "docs/experiments/fault_tolerance.md": "docs",
}
_BLOCK = re.compile(r"(<!-- generated:([\w-]+) -->)(.*?)(<!-- /generated:\2 -->)", re.S)

FIG8_MM, LONG_MM, FIG4_MM, RHO_MARK = 0.75, 1.0, 1.60, -0.8
BASES = (("all", "8 learned states"), ("A,C,E,G", "A, C, E, G"), ("B,D,F,H", "B, D, F, H"))


# ---------------------------------------------------------------------------- reading a run
def load_run(run_dir: Path) -> dict:
    """A run's ``summary.json``, with the per-seed checks the pages need added to its results."""
    summary = json.loads((run_dir / "summary.json").read_text())
    g = summary["results"].get("generalization")
    if g is not None and "idw_faster_every_seed" not in g:
        g["idw_faster_every_seed"] = _idw_faster_every_seed(run_dir, summary)
    return summary


def _idw_faster_every_seed(run_dir: Path, summary: dict) -> bool | None:
    """Fig. 10 per seed: the geometric-mean best loss of idw below random in iterations 1-5."""
    seeds = summary["settings"]["seeds"]
    it = summary["results"]["generalization"]["iterations"]
    k = min(5, it)
    verdicts = []
    for s in seeds:
        paths = [
            run_dir / "generalization" / f"inside-{it}it-seed{s}" / "results.json",
            run_dir / "generalization" / f"inside-random-seed{s}" / "results.json",
        ]
        if not all(p.exists() for p in paths):
            return None
        idw, rnd = (
            np.exp(np.log(json.loads(p.read_text())["mean_best_loss_per_iteration"][:k]))
            for p in paths
        )
        verdicts.append(bool(np.all(np.asarray(idw) < np.asarray(rnd))))
    return all(verdicts)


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
    """One claim of the paper as measured: ``status`` is reproduced / not / deviation / none."""

    key: str
    status: str
    text: str


def _every(values, ok) -> bool:
    return all(ok(v) for v in values)


def verdicts(summary: dict, others: list[dict]) -> list[Verdict]:
    """The paper's headline claims, each with its numbers and a verdict robust to ``others``.

    A claim is "reproduced" when every seed meets the paper's mark, in this run, in the extra
    seeds of ``others`` (kind "seeds", merged into the per-seed numbers) and on the other
    machines of ``others`` (kind "machine"; a mean above the mark counts as failing: some seed
    is above it). A claim measured on fewer seeds than the run has is not reproduced. "not"
    otherwise; "deviation" for what holds only with a documented deviation; "none" where the
    paper gives no mark.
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
                texts.append(f"{fmt(o[key])} on {o['label']}")
                oks.append(ok(o[key]))
        return "".join(", " + t for t in texts), oks

    def verdict(key, ok_here, oks, text):
        out.append(Verdict(key, "reproduced" if ok_here and all(oks) else "not", text))

    if "learning" in R:
        e = R["learning"]["mean_error_mm_per_seed"]
        t, oks = on_machines(
            "learning_mean_error_mm_per_seed",
            _span,
            lambda v: _every(v, lambda x: x <= FIG4_MM),
        )
        verdict(
            "fig4",
            _every(e, lambda x: x <= FIG4_MM),
            oks,
            f"Fig. 4, the eight targets learned: {_span(e)} mm per seed{t}; paper "
            f"{FIG4_MM:.2f} ± 0.83 mm.",
        )
    if "compare" in R:
        ok = bool(R["compare"].get("two_faster_every_seed"))
        verdict(
            "fig7",
            ok,
            [],
            "Fig. 7: two networks learn faster than one"
            + (", on every seed." if ok else " on some seeds only."),
        )
    G = R.get("generalization")
    if G:
        it, long_it, nt = G["iterations"], G["long_iterations"], G["n_targets"]
        ok = bool(G.get("idw_faster_every_seed"))
        verdict(
            "fig10",
            ok,
            [],
            "Fig. 10: the inverse-distance start leads random starts in iterations 1-5"
            + (", on every seed." if ok else " on some seeds only."),
        )
        e = G["short_mean_error_mm_per_seed"]
        t, oks = on_machines(
            "short_mean_error_mm", lambda v: f"{_mm(v)} mm mean", lambda v: v <= FIG8_MM
        )
        verdict(
            "fig8",
            _every(e, lambda x: x <= FIG8_MM),
            oks,
            f"Fig. 8, {nt} new targets after {it} iterations: {_span(e)} mm per seed{t}; paper "
            f"{FIG8_MM} ± 0.67 mm.",
        )
        e = G["long_mean_error_mm_per_seed"]
        t, oks = on_machines(
            "long_mean_error_mm", lambda v: f"{_mm(v)} mm mean", lambda v: v < LONG_MM
        )
        verdict(
            "fig8-long",
            _every(e, lambda x: x < LONG_MM),
            oks,
            f"The same targets after {long_it} iterations: {_span(e)} mm per seed{t}; paper "
            "below 1 mm.",
        )
        per_basis = {}
        own = G.get("basis_mean_error_mm_by_training_seed")  # a run that searched every seed
        for basis, _ in BASES:
            d = {seeds[0]: G["basis_mean_error_mm"][basis]}
            for o in [{"basis_mean_error_mm_by_training_seed": own}] if own else extra:
                for s, v in o.get("basis_mean_error_mm_by_training_seed", {}).items():
                    if basis in v:
                        d[int(s)] = v[basis]
            vals = [d[s] for s in sorted(d)]
            oks = [o["basis_mean_error_mm"][basis] < LONG_MM for o in machines
                   if basis in o.get("basis_mean_error_mm", {})]  # fmt: skip
            per_basis[basis] = (vals, _every(vals, lambda x: x < LONG_MM) and all(oks), len(d))
        vals, ok, k = per_basis["all"]
        note = "per seed" if k >= len(seeds) else f"seed {seeds[0]} only"
        verdict(
            "fig11-8",
            ok and k >= len(seeds),
            [],
            f"Fig. 11, latent space of the 8 learned states, {long_it} iterations: "
            f"{_span(vals)} mm {note}; paper below 1 mm.",
        )
        four = [per_basis[b] for b in ("A,C,E,G", "B,D,F,H")]
        note = "per seed" if min(x[2] for x in four) >= len(seeds) else f"seed {seeds[0]} only"
        verdict(
            "fig11-4",
            all(x[1] and x[2] >= len(seeds) for x in four),
            [],
            f"Fig. 11, latent spaces of 4 learned states: A, C, E, G {_span(four[0][0])} mm, "
            f"B, D, F, H {_span(four[1][0])} mm {note}; paper below 1 mm.",
        )
    F = R.get("fault_tolerance")
    for g in ("linearized", "trajectory"):
        if not F or g not in F:
            continue
        rho = list(F[g]["spearman_rho"].values())
        n_seeds = 1
        own = F[g].get("spearman_rho_by_training_seed")  # a run that analysed every seed
        sources = (
            [{"spearman_rho_by_training_seed": {k: {g: v} for k, v in own.items()}}]
            if own
            else extra
        )
        for o in sources:
            for s, d in o.get("spearman_rho_by_training_seed", {}).items():
                if g in d and int(s) != F[g]["training_seed"]:
                    rho += list(d[g].values())
                    n_seeds += 1
        ok = _every(rho, lambda x: x <= RHO_MARK) and F[g]["grows_with_norm"]
        texts, oks = [], []
        for o in machines:
            for norm, v in o.get("spearman_rho", {}).get(g, {}).items():
                texts.append(f"{v:.2f} at noise norm {float(norm):g} on {o['label']}")
                oks.append(v <= RHO_MARK)
        seeds_txt = f"seeds {seeds[0]}-{seeds[0] + n_seeds - 1}" if n_seeds > 1 else "seed 0"
        rho_txt = f"Spearman ρ {_rho_span(rho)} ({seeds_txt}, every noise norm)"
        if g == "linearized":
            verdict(
                "fig12-paper",
                ok and n_seeds >= 1,
                oks,
                f"Fig. 12 with the paper's Gramian: {rho_txt}; the mark used here, as the paper "
                f"gives no number, is ρ ≤ {RHO_MARK} at every norm.",
            )
        else:
            robust = ok and all(oks)
            out.append(
                Verdict(
                    "fig12-reaches",
                    "deviation",
                    f"Fig. 12 with the Gramian linearized along the reaches: {rho_txt}"
                    + (f", but {', '.join(texts)}" if texts and not all(oks) else "")
                    + (": a yes everywhere." if robust else ": not a yes on every machine."),
                )
            )
    fl = R.get("floor")
    if fl:
        t2 = [v["mean_error_mm"] for v in fl.values() if v["init"] == "table2"]
        df = [v["mean_error_mm"] for v in fl.values() if v["init"] == "default"]
        out.append(
            Verdict(
                "execution-network",
                "deviation",
                f"The execution network: with Table II as written, the best initial states reach "
                f"A-H only to {_span(t2)} mm (seed 0); `ExecutionInit.default()` to "
                f"{_floor_span(df)} mm. Every result above uses the default.",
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
    parts = []
    U, B = R.get("untrained_targets"), R.get("bptt")
    if U:
        parts.append(
            f"Fig. 6, {U['n_targets']} untrained targets on the circle: "
            f"{_mm(U['mean_error_mm'])} ± {_mm(U['std_error_mm'])} mm"
        )
    if B:
        e = [m["mean_error_mm"] for m in B["BPTT"]]
        t, _ = on_machines("bptt_mean_error_mm_per_seed", _span, lambda v: True)
        parts.append(f"BPTT, the same network by gradients: {_span(e)} mm per seed{t}")
    if parts:
        out.append(Verdict("no-mark", "none", "; ".join(parts) + "."))
    return out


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
    machines = [o["label"] for o in others if o.get("kind") == "machine"]
    head = (
        f"From the {'quick' if summary.get('quick') else 'full'} reproduction "
        f"([results]({L['res']}): seeds "
        f"{', '.join(map(str, seeds))}, {_minutes(summary['wall_time_s'])} min on a 2-core CPU)"
        + (f" and {' and '.join(machines)}" if machines else "")
        + ". A claim counts as reproduced when every seed meets the paper's mark on every "
        "machine."
    )
    sections = [
        ("Reproduced", "reproduced"),
        ("Not reproduced", "not"),
        (f"Holds only with a documented deviation ([deviations]({L['dev']}))", "deviation"),
        ("No mark in the paper", "none"),
    ]
    lines = [head, ""]
    for title, st in sections:
        items = [v for v in vs if v.status == st]
        if not items:
            continue
        lines += [f"**{title}**", ""]
        lines += [f"- {v.text}" for v in items]
        lines.append("")
    lines.pop()
    if flavor == "readme":
        return "\n".join("> " + x if x else ">" for x in lines)
    return '!!! abstract "What is reproduced"\n\n' + "\n".join(
        "    " + x if x else "" for x in lines
    )


def machines_table(summary: dict, others: list[dict]) -> str:
    """This run beside the other runs of the same settings (the spread over machines)."""
    R = summary["results"]
    cols = [o for o in others if "wall_time_s" in o]  # full runs on other machines
    rows = []

    def per_seed(v):
        return " / ".join(_mm(x) for x in v)

    def mean_pm(m, s):
        return f"{_mm(m)} ± {_mm(s)} mm"

    def row(label, here, key, fmt):
        rows.append([label, here] + [fmt(o) if key in o else "-" for o in cols])

    L, G, F = R.get("learning"), R.get("generalization"), R.get("fault_tolerance")
    if L:
        row(
            "motion learning, mm per seed",
            per_seed(L["mean_error_mm_per_seed"]),
            "learning_mean_error_mm_per_seed",
            lambda o: per_seed(o["learning_mean_error_mm_per_seed"]),
        )
    if R.get("bptt"):
        row(
            "BPTT, mm per seed",
            per_seed([m["mean_error_mm"] for m in R["bptt"]["BPTT"]]),
            "bptt_mean_error_mm_per_seed",
            lambda o: per_seed(o["bptt_mean_error_mm_per_seed"]),
        )
    if G:
        row(
            f"{G['iterations']} iterations, {G['n_targets']} new targets",
            mean_pm(G["short_mean_error_mm"], G["short_std_error_mm"]),
            "short_mean_error_mm",
            lambda o: mean_pm(o["short_mean_error_mm"], o["short_std_error_mm"]),
        )
        row(
            f"{G['long_iterations']} iterations",
            mean_pm(G["long_mean_error_mm"], G["long_std_error_mm"]),
            "long_mean_error_mm",
            lambda o: mean_pm(o["long_mean_error_mm"], o["long_std_error_mm"]),
        )
        row(
            "Fig. 11, B, D, F, H (seed 0)",
            f"{_mm(G['basis_mean_error_mm']['B,D,F,H'])} mm",
            "basis_mean_error_mm",
            lambda o: f"{_mm(o['basis_mean_error_mm']['B,D,F,H'])} mm",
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
            rows[(F[g]["training_seed"], g)] = (_norms(F[g]["spearman_rho"]), dev and _norms(dev))
    for o in others:
        if o.get("kind") != "seeds":
            continue
        for s, d in o.get("spearman_rho_by_training_seed", {}).items():
            dev = o.get("mean_deviation_mm_by_training_seed", {}).get(s, {})
            for g in label:
                if g in d:
                    rows[(int(s), g)] = (_norms(d[g]), dev.get(g) and _norms(dev[g]))
    norms = sorted({n for rho, _ in rows.values() for n in rho})
    head = " / ".join(f"{n:g}" for n in norms)
    out = [
        f"| training seed | Gramian | Spearman ρ at noise norm {head} | mean deviation over the "
        "25 sets, mm |",
        "|---|---|---|---|",
    ]
    for (seed, g), (rho, dev) in sorted(rows.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        r = " / ".join(f"{rho[n]:.2f}" if n in rho else "-" for n in norms)
        v = " / ".join(f"{dev[n]:.1f}" if n in dev else "-" for n in norms) if dev else "-"
        out.append(f"| {seed} | {label[g]} | {r} | {v} |")
    for o in others:
        if o.get("kind") == "machine" and "trajectory" in o.get("spearman_rho", {}):
            rho = _norms(o["spearman_rho"]["trajectory"])
            r = " / ".join(f"{rho[n]:.2f}" if n in rho else "-" for n in norms)
            out.append(f"| {o.get('spearman_training_seed', 0)}, {o['label']} | "
                       f"{label['trajectory']} | {r} | - |")  # fmt: skip
    return "\n".join(out)


def values(summary: dict, others: list[dict]) -> dict[str, str]:
    """Inline numbers of the pages (``<!-- generated:NAME -->``), by name."""
    R = summary["results"]
    minutes = [summary["wall_time_s"]] + [o["wall_time_s"] for o in others if "wall_time_s" in o]
    out = {"reproduction-minutes": "-".join(sorted({_minutes(m) for m in minutes}, key=float))}
    if "learning" in R:
        w = R["learning"]["wall_time_s"]
        out["train-minutes"] = "-".join(sorted({_minutes(min(w)), _minutes(max(w))}, key=float))
        e = R["learning"]["episodes"]
        out["train-episodes"] = f"{e[0]:,}".replace(",", " ")
        out["learning-error-span"] = _span(R["learning"]["mean_error_mm_per_seed"])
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
        "| experiment | paper | measured | setting | meets the paper |",
        "|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        lines.append(
            f"| {row['experiment']} | {row['paper']} | {row['measured']} | {row['setting']} | "
            f"{mark[row['meets']]} |"
        )
    lines += [
        "",
        "Errors are final hand-to-target distances, mean ± std over the targets and seeds. "
        "A yes needs every seed to meet the mark; a row measured on one seed says so in its "
        "setting. Geometric means (of losses) are the exponential of the mean logarithm.",
        "",
        "## Same seed, same result: on one machine",
        "",
        "A run repeats bit for bit on the same machine, torch build and thread count. On another "
        "CPU the floating-point rounding differs, training is chaotic, and the same code and "
        "seeds give different numbers. The verdicts at the top of the README and of the home "
        "page count every run below.",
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
