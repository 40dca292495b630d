"""docs/execution_network.md and docs/deviations.md: the execution network's floor, per target."""

from __future__ import annotations

import json

from .common import DATA, _floor_span, _mm, _table

TARGETS = ("A (0°)", "B (45°)", "C (90°)", "D (135°)", "E (180°)", "F (225°)", "G (270°)",
           "H (315°)")  # fmt: skip


def _floors(summary: dict, init: str) -> dict[int, dict]:
    fl = summary["results"].get("floor", {})
    return {int(v["seed"]): v for v in fl.values() if v["init"] == init}


def floor_table(summary: dict) -> str:
    """Final distance to each target from the best initial states, Table II and the default."""
    t2, df = _floors(summary, "table2"), _floors(summary, "default")
    s = min(set(t2) & set(df))
    a, b = t2[s]["final_error_mm"], df[s]["final_error_mm"]
    rows = [[name, f"{x:.2f}", f"{y:.4f}"] for name, x, y in zip(TARGETS, a, b, strict=True)]
    rows.append(
        ["**mean**", f"**{t2[s]['mean_error_mm']:.2f}**", f"**{df[s]['mean_error_mm']:.4f}**"]
    )
    rows.append(["wall time (s)", f"{t2[s]['wall_time_s']:.0f}", f"{df[s]['wall_time_s']:.0f}"])
    return _table(["target", "Table II", "default"], rows)


FIGURE = DATA.parent / "floor_seed0.json"  # the floor figure's own run


def floor_values(summary: dict) -> dict[str, str]:
    t2, df = _floors(summary, "table2"), _floors(summary, "default")
    if not t2 or not df:
        return {}
    s = min(t2)
    others = sorted(set(df) - {s})
    fig = json.loads(FIGURE.read_text()) if FIGURE.exists() else {}
    return {
        "floor-figure-table2": _mm(fig["table2"]["mean_error_mm"]) if fig else "-",
        "floor-seed": str(s),
        "floor-table2": _mm(t2[s]["mean_error_mm"]),
        "floor-default": f"{df[s]['mean_error_mm']:.4f}",
        "floor-default-seeds": _floor_span([v["mean_error_mm"] for v in df.values()]),
        "floor-other-seeds": "; ".join(
            f"seed {k} {df[k]['mean_error_mm']:.4f} mm mean "
            f"(max {max(df[k]['final_error_mm']):.4f})"
            for k in others
        ),
    }
