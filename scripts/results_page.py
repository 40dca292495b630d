"""Write docs/results.md and docs/figures/results/ from a ``neuromotor reproduce`` directory.

    python scripts/results_page.py RUN_DIR

The page holds the summary table of RUN_DIR/summary.json and every figure of RUN_DIR/figures.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(run_dir: str) -> None:
    run = Path(run_dir)
    summary = json.loads((run / "summary.json").read_text())
    dest = ROOT / "docs" / "figures" / "results"
    dest.mkdir(parents=True, exist_ok=True)
    for old in dest.glob("*.png"):
        old.unlink()
    for name in summary["figures"]:
        shutil.copyfile(run / "figures" / name, dest / name)
    md = (run / "summary.md").read_text().splitlines()
    table = [line for line in md if line.startswith("|")]
    s = summary["settings"]
    lines = [
        "# Results",
        "",
        "The numbers and figures of one full `neuromotor reproduce` run (default settings: "
        f"seeds {', '.join(map(str, s['seeds']))}, {s['episodes']} episodes per main run), "
        f"on {summary['machine']}, torch {summary['torch']}, one thread per run, "
        f"{summary['workers']} runs in parallel; total wall time "
        f"{summary['wall_time_s'] / 60:.0f} min. The experiment pages discuss them.",
        "",
        *table,
        "",
        "Errors are final hand-to-target distances, mean +- std over the targets (and seeds).",
        "",
        "## Figures",
        "",
    ]
    captions = summary.get("figure_captions", {})
    for name in summary["figures"]:  # in the paper's order (reproduce sorts them)
        caption = captions.get(name, name.removesuffix(".png").replace("_", " "))
        lines += [f"![{caption}](figures/results/{name})", "", f"*{caption}*", ""]
    (ROOT / "docs" / "results.md").write_text("\n".join(lines))
    print(f"wrote docs/results.md with {len(summary['figures'])} figures")


if __name__ == "__main__":
    main(sys.argv[1])
