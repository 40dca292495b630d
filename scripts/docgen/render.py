"""The generated blocks of the pages: which page has which, and how a page is filled in."""

from __future__ import annotations

import re

from .common import ROOT, _minutes, _span
from .execution_network import floor_table, floor_values
from .generalization import generalization_results, generalization_values, rho_table
from .human_like import human_floor
from .machines import fault_tolerance_table, fault_tolerance_values, machines_table
from .motion_learning import (
    bptt_values,
    compare_table,
    learning_table,
    learning_values,
    untrained_table,
)
from .verdicts import verdict_block, verdict_summary

PAGES = {
    "README.md": "readme",
    "docs/index.md": "docs",
    "docs/howto.md": "docs",
    "docs/deviations.md": "docs",
    "docs/execution_network.md": "docs",
    "docs/learning.md": "docs",
    "docs/experiments/motion_learning.md": "docs",
    "docs/experiments/fault_tolerance.md": "docs",
    "docs/experiments/generalization.md": "docs",
    "docs/human_like.md": "docs",
}
_BLOCK = re.compile(r"(<!-- generated:([\w-]+) -->)(.*?)(<!-- /generated:\2 -->)", re.S)

BLOCKS = {  # name -> the block's text (a table or a list, on lines of its own)
    "verdicts": lambda s, o, f: verdict_block(s, o, f),
    "verdict-summary": lambda s, o, f: verdict_summary(s, o, f),
    "machines": lambda s, o, f: machines_table(s, o),
    "fault-tolerance": lambda s, o, f: fault_tolerance_table(s, o),
    "rho-table": lambda s, o, f: rho_table(s),
    "generalization-results": lambda s, o, f: generalization_results(s),
    "human-floor": lambda s, o, f: human_floor(s),
    "learning-table": lambda s, o, f: learning_table(s),
    "untrained-table": lambda s, o, f: untrained_table(s),
    "compare-table": lambda s, o, f: compare_table(s),
    "floor-table": lambda s, o, f: floor_table(s),
}


def values(summary: dict, others: list[dict]) -> dict[str, str]:
    """Inline numbers of the pages (``<!-- generated:NAME -->``), by name."""
    R = summary["results"]
    out = {"reproduction-minutes": _minutes(summary["wall_time_s"])}
    out["reproduction-load"] = (
        f"{summary['machine']}, {summary.get('workers', 1)} runs in parallel, "
        f"{summary.get('torch_threads', 1)} torch thread each"
    )
    if "learning" in R:
        w = R["learning"]["wall_time_s"]
        out["train-minutes"] = "-".join(sorted({_minutes(min(w)), _minutes(max(w))}, key=float))
        out["train-seconds"] = f"{min(w):.0f}-{max(w):.0f}"
        e = R["learning"]["episodes"]
        out["train-episodes"] = f"{e[0]:,}".replace(",", " ")
        out["learning-error-span"] = _span(R["learning"]["mean_error_mm_per_seed"])
    out.update(generalization_values(summary))
    out.update(learning_values(summary))
    out.update(floor_values(summary))
    out.update(bptt_values(summary))
    out.update(fault_tolerance_values(summary, others))
    return out


def render_pages(summary: dict, others: list[dict]) -> dict[str, str]:
    """Each page of ``PAGES`` with its generated blocks filled in (pages without blocks omitted).

    An inline value's marker never starts a line: Markdown would read the line as an HTML block
    and split the paragraph there.
    """
    vals = values(summary, others)
    out = {}
    for rel, flavor in PAGES.items():
        path = ROOT / rel
        if not path.exists():
            continue
        text = path.read_text()

        def fill(m, flavor=flavor, rel=rel, text=text):
            name = m[2]
            if name in BLOCKS:
                body = "\n" + BLOCKS[name](summary, others, flavor) + "\n"
            elif name in vals:
                line_start = m.start() == 0 or text[m.start() - 1] == "\n"
                if line_start:
                    raise SystemExit(f"{rel}: the inline block {name!r} starts a line")
                body = vals[name]
            else:
                raise SystemExit(f"{rel}: unknown generated block {name!r}")
            return m[1] + body + m[4]

        new = _BLOCK.sub(fill, text)
        if _BLOCK.search(text):
            out[rel] = new
    return out
