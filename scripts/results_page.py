"""Write the reproduction's numbers into the docs from one source: a ``neuromotor reproduce`` run.

    python scripts/results_page.py RUN_DIR     # a new run: every file below
    python scripts/results_page.py             # the pages again, from docs/data/ (no run needed)
    python scripts/results_page.py --check     # exit 1 if a page differs from what docs/data/ gives

With RUN_DIR it writes ``docs/data/reproduction.json`` (the run's ``summary.json``, plus what
the pages need from the run's folders), the one source of every number below, and copies the
run's figures to ``docs/figures/results/``.

With or without RUN_DIR it rewrites ``docs/results.md`` (the summary table, the spread over
machines, every figure with its caption) and, between ``<!-- generated:NAME -->`` and
``<!-- /generated:NAME -->`` markers, the blocks of the pages of ``PAGES``: ``verdicts`` and
``verdict-summary`` (the paper's claims classified on this run's seeds, the project's own goals,
and the robustness notes of ``docs/data/other_runs.json``: runs of older code or on other
machines, which decide no verdict), ``machines``, the tables of the experiment pages, and inline
values such as ``reproduction-minutes``. An inline value's marker never starts a line (Markdown
would split the paragraph there); the script refuses a page where one does.

The code lives in ``scripts/docgen/``, one module per page (``verdicts``, ``machines``,
``motion_learning``, ``execution_network``, ``generalization``, ``human_like``, ``results``;
``render`` lists the pages and fills the blocks in, ``common`` reads the data and formats
numbers); this script is its command line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # scripts/docgen

from docgen import render  # noqa: E402
from docgen.common import (  # noqa: E402
    DATA,
    OTHERS,
    ROOT,
    _eq32_gamma,
    _plane_speeds,
    load_data,
    load_others,
    load_run,
)
from docgen.generalization import (  # noqa: E402
    _plane,
    generalization_results,
    generalization_values,
    rho_table,
)
from docgen.human_like import human_floor  # noqa: E402
from docgen.machines import fault_tolerance_table, machines_table  # noqa: E402
from docgen.render import PAGES, render_pages, values  # noqa: E402
from docgen.results import only_note, results_markdown, results_page  # noqa: E402
from docgen.verdicts import PAPER as PAPER_STATUSES  # noqa: E402
from docgen.verdicts import (  # noqa: E402
    Verdict,
    classify,
    robustness_notes,
    verdict_block,
    verdict_summary,
    verdicts,
)

__all__ = [
    "DATA", "OTHERS", "PAGES", "PAPER_STATUSES", "classify", "render", "robustness_notes",
    "verdict_summary", "ROOT", "Verdict", "_eq32_gamma", "_plane", "_plane_speeds",
    "fault_tolerance_table", "generalization_results", "generalization_values", "human_floor",
    "load_data", "load_others", "load_run", "machines_table", "only_note", "render_pages",
    "results_markdown", "results_page", "rho_table", "values", "verdict_block", "verdicts",
]  # fmt: skip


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
    pages = render_pages(summary, others)
    pages["docs/results.md"] = results_markdown(summary, others)
    for rel, text in pages.items():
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
