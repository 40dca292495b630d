"""docs/results.md: the summary table of a run, the spread over machines and every figure."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from .common import ROOT, _minutes
from .machines import machines_table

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
    return results_markdown(summary, others)


def _episodes(summary: dict) -> str:
    """Episodes per main run as trained (whole updates), e.g. ``420 160``."""
    e = summary["results"].get("learning", {}).get("episodes")
    v = e[0] if e else summary["settings"]["learning"]["episodes"]
    return f"{v:,}".replace(",", " ")


def _pm(text: str) -> str:
    """The reproduction's "+-" as "±"."""
    return text.replace("+-", "±")


def results_markdown(summary: dict, others: list[dict]) -> str:
    """docs/results.md from the data alone (the figures already in docs/figures/results/)."""
    mark = {True: "yes", False: "**no**", None: "-"}
    s = summary["settings"]
    lines = [
        "# Results",
        "",
        f"The numbers and figures of one {'quick' if summary.get('quick') else 'full'} "
        f"`neuromotor reproduce` run ({'--quick' if summary.get('quick') else 'default'} "
        f"settings: seeds {', '.join(map(str, s['seeds']))}, {_episodes(summary)} "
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
            f"| {row['experiment']} | {_pm(row['paper'])} | {_pm(row['measured'])} | "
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
        "page count only this run; the other runs below are robustness notes, and a run of "
        "older code shows only the numbers that today's code measures the same way (its note "
        "says which code).",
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
