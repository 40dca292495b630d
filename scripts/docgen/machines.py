"""The spread over machines (README.md, docs/index.md, docs/results.md) and Fig. 12's table."""

from __future__ import annotations

from .common import _code, _mean_pm, _minutes, _norms, _per_seed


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


def fault_tolerance_values(summary: dict, others: list[dict]) -> dict[str, str]:
    """Spearman rho's span per Gramian: this run's seeds, and the seeds older code analysed."""
    from .common import _rho_span

    F = summary["results"].get("fault_tolerance", {})
    out = {}
    for g, name in (("linearized", "rho-paper"), ("trajectory", "rho-reaches")):
        if g not in F:
            continue
        here = list(_norms(F[g]["spearman_rho"]).values())
        text = f"{_rho_span(here)} (seed {F[g]['training_seed']}"
        for o in others:
            by = o.get("spearman_rho_by_training_seed", {})
            rho = [r for d in by.values() for r in d.get(g, {}).values()]
            if o.get("kind") == "seeds" and rho:
                ss = " and ".join(sorted(by, key=int))
                text += f"; {_rho_span(rho)} on seeds {ss}, older code{_code(o)}"
        out[name] = text + ")"
    return out
