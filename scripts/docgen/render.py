"""The generated blocks of the pages: which page has which, and how a page is filled in."""

from __future__ import annotations

import re

from .common import ROOT, _minutes, _span
from .generalization import generalization_results, generalization_values, rho_table
from .human_like import human_floor
from .machines import fault_tolerance_table, machines_table
from .verdicts import verdict_block

PAGES = {
    "README.md": "readme",
    "docs/index.md": "docs",
    "docs/howto.md": "docs",
    "docs/experiments/fault_tolerance.md": "docs",
    "docs/experiments/generalization.md": "docs",
    "docs/human_like.md": "docs",
}
_BLOCK = re.compile(r"(<!-- generated:([\w-]+) -->)(.*?)(<!-- /generated:\2 -->)", re.S)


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
