"""The tables of docs/experiments/generalization.md that come from
docs/data/generalization_speed_and_folds.json are the data's (page and data agree).

Run this file as a script to rewrite the tables from the data:
``python tests/test_docs_generalization_data.py``.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "experiments" / "generalization.md"
DATA = ROOT / "docs" / "data" / "generalization_speed_and_folds.json"

SET_NAMES = {
    "fig8": "Fig. 8 (seed 2022)",
    "heldout": "held-out (seed 7)",
    "inside": "inside the circle (seed 11)",
    "circle": "on the circle",
}
VARIANTS = [
    ("fd_rho4", "4", "every iteration (the default)"),
    ("every5_rho4", "4", "every 5 iterations"),
    ("broyden_rho4", "4", "after a rejected step only"),
    ("fd_rho3", "3", "every iteration"),
    ("broyden_rho3", "3", "after a rejected step only"),
]


def fold_growth(data: dict) -> str:
    g = data["growth"]["predictions"]
    rows = [
        "| target set | prediction | + sweep (908) | + 40 solved | + 100 solved | + 200 solved "
        "| search from the 200-grown library |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, name in SET_NAMES.items():
        for i, pred in enumerate(("affine", "fold")):
            e = g[pred][key][1:]  # from "+ sweep" on
            grown = g[pred]["search_from_grown"][key]["mean_error_mm"]
            cells = " | ".join(f"{x:.2f}" for x in e)
            rows.append(f"| {name if i == 0 else ''} | {pred} | {cells} | {grown:.2f} |")
    return "\n".join(rows)


def broyden(data: dict) -> str:
    f, h = data["variants"]["fig8"], data["variants"]["heldout"]
    rows = [
        "| rho | fresh Jacobian | Fig. 8 targets | held-out targets "
        "| rollouts per target (Fig. 8 / held-out) |",
        "|---|---|---|---|---|",
    ]
    for key, rho, what in VARIANTS:
        rows.append(
            f"| {rho} | {what} | {f[key]['mean_mm']:.2f} | {h[key]['mean_mm']:.2f} | "
            f"{f[key]['rollouts_per_target']:.0f} / {h[key]['rollouts_per_target']:.0f} |"
        )
    return "\n".join(rows)


def _s(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"


def speed(data: dict) -> str:
    rows = [
        "| code | flags | load | whole process | its CPU | `wall_time_s` | `cpu_time_s` "
        "| error (mm) | rollouts per target |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data["speed"]:
        flags = " ".join(r["flags"]).replace("--set ", "") or "(defaults)"
        code = "before" if r["label"].startswith("before") else "after"
        rows.append(
            f"| {code} | `{flags}` | {r['load_avg_1min']:.1f} | {_s(r['whole_process_s'])} | "
            f"{_s(r.get('whole_process_cpu_s'))} | {_s(r['wall_time_s'])} | "
            f"{_s(r.get('cpu_time_s'))} | {r['mean_error_mm']:.3f} | "
            f"{r['rollouts_per_target']:.0f} |"
        )
    return "\n".join(rows)


BLOCKS = {"fold-growth": fold_growth, "broyden-table": broyden, "speed-table": speed}


def _block(text: str, name: str) -> str:
    m = re.search(rf"<!-- {name} -->\n(.*?)\n<!-- /{name} -->", text, re.S)
    assert m, f"block {name} missing from {PAGE.name}"
    return m.group(1)


def test_the_generalization_page_tables_are_the_datas():
    data = json.loads(DATA.read_text())
    text = PAGE.read_text()
    for name, render in BLOCKS.items():
        assert _block(text, name) == render(data), name


def test_a_changed_number_is_seen():
    data = json.loads(DATA.read_text())
    data["growth"]["predictions"]["fold"]["fig8"][2] += 0.01
    assert fold_growth(data) != _block(PAGE.read_text(), "fold-growth")


if __name__ == "__main__":
    data = json.loads(DATA.read_text())
    text = PAGE.read_text()
    for name, render in BLOCKS.items():
        text = re.sub(
            rf"(<!-- {name} -->\n).*?(\n<!-- /{name} -->)",
            lambda m, r=render: m.group(1) + r(data) + m.group(2),
            text,
            flags=re.S,
        )
    PAGE.write_text(text)
