"""docs/human_like.md: the floor of the human-like task and the measures table."""

from __future__ import annotations

from .common import _f, _table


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
