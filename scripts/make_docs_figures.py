"""Regenerate the explanatory figures of the docs (task geometry, execution-network floors).

    OMP_NUM_THREADS=1 python scripts/make_docs_figures.py           # figures from docs/data
    OMP_NUM_THREADS=1 python scripts/make_docs_figures.py --floor   # recompute the floors first

Figures written to ``docs/figures``:

- ``task_geometry.png``: the arm at the start posture S, the 14 cm circle around the hand, the
  eight learned targets A-H, the 20 untrained targets of Fig. 6 and the 40 new targets of
  Figs. 8, 10 and 11, from the library's own task and target definitions (no run needed).
- ``floor_table2_vs_default.png``: the execution network's floor per target A-H (the final
  hand error of the best initial states, Levenberg-Marquardt through the plant) for Table II
  as written and for the default initialization, network seed 0, from
  ``docs/data/floor_seed0.json``. ``--floor`` recomputes that file (``exec_floor`` for both
  initializations, about 5 minutes on one thread).

The figures are deterministic (PNGs written without a timestamp). ``tests/test_docs_figures.py``
checks the geometry against the library and the stored floors against their summary.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from neuromotor.experiments._context import TARGET_SAMPLE_SEED, uniform_in_circle  # noqa: E402
from neuromotor.experiments.untrained_targets import angles_deg  # noqa: E402
from neuromotor.plant.kinematics import HandKinematics  # noqa: E402
from neuromotor.task import TARGET_NAMES, CenterOutTask  # noqa: E402
from neuromotor.units import DEG  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
FLOOR_JSON = ROOT / "docs" / "data" / "floor_seed0.json"
F64 = torch.float64
plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 110})


def _save(fig, name: str) -> Path:
    fig.tight_layout()
    path = FIGURES / name
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


def task_points() -> dict:
    """The points of ``task_geometry.png`` (m, thorax frame): start, arm, A-H, Figs. 6 and 8."""
    kin = HandKinematics().to(F64)
    task = CenterOutTask().bind(kin)
    p_S = task.start_hand(dtype=F64)
    q_S = task.start_posture(dtype=F64)
    with torch.no_grad():
        arm = kin.points(q_S.unsqueeze(0))
    fig6 = torch.tensor(angles_deg(20), dtype=F64) * DEG
    fig8 = uniform_in_circle(40, task.radius_m, TARGET_SAMPLE_SEED)
    fig8_xy = [
        (p_S[0].item() + r * math.cos(a * DEG), p_S[1].item() + r * math.sin(a * DEG))
        for a, r in fig8
    ]
    return {
        "start_posture_deg": [v / DEG for v in task.start_posture_rad],
        "p_S": p_S.tolist(),
        "radius_m": task.radius_m,
        "arm": {k: v[0].tolist() for k, v in arm.items()},
        "targets": task.targets(dtype=F64).tolist(),
        "fig6": task.circle(fig6).tolist(),
        "fig6_angles_deg": angles_deg(20),
        "fig8": fig8_xy,
    }


def task_geometry_figure() -> Path:
    pts = task_points()
    cm = 100.0
    p_S = np.array(pts["p_S"]) * cm
    fig, ax = plt.subplots(figsize=(7.2, 6.6))
    arm = np.array([pts["arm"][k] for k in ("shoulder", "elbow", "wrist", "hand")]) * cm
    ax.plot(arm[:, 0], arm[:, 1], "-o", color="0.35", lw=3, ms=6, zorder=2)
    ax.annotate("shoulder", arm[0], xytext=(6, 4), textcoords="offset points")
    ax.annotate("elbow", arm[1], xytext=(6, -10), textcoords="offset points")
    sh, el = pts["start_posture_deg"]
    ax.annotate(
        f"S: shoulder_elv {sh:g}°, elbow_flexion {el:g}°",
        p_S,
        xytext=(p_S[0] - 34, p_S[1] + 9),
        textcoords="data",
        ha="left",
        arrowprops=dict(arrowstyle="-", color="0.5", lw=0.8),
    )
    a = np.linspace(0, 2 * np.pi, 361)
    r = pts["radius_m"] * cm
    ax.plot(p_S[0] + r * np.cos(a), p_S[1] + r * np.sin(a), color="C0", lw=1)
    fig8 = np.array(pts["fig8"]) * cm
    ax.plot(fig8[:, 0], fig8[:, 1], "x", color="C2", ms=5, label="40 new targets (Figs. 8, 10, 11)")
    fig6 = np.array(pts["fig6"]) * cm
    ax.plot(
        fig6[:, 0],
        fig6[:, 1],
        "o",
        mfc="white",
        color="C1",
        ms=5,
        label="20 untrained targets (Fig. 6): 13.5° + 18° k",
    )
    t = np.array(pts["targets"]) * cm
    ax.plot(t[:, 0], t[:, 1], "s", color="C3", ms=7, label="learned targets A-H (Fig. 3)")
    for name, (x, y) in zip(TARGET_NAMES, t, strict=True):
        d = np.array([x, y]) - p_S
        off = 1.7 * d / np.linalg.norm(d)
        ax.text(x + off[0], y + off[1], name, ha="center", va="center", weight="bold")
    ax.plot(*p_S, "k*", ms=11, label="hand at S (p_S)", zorder=3)
    ax.annotate(
        "",
        xy=(p_S[0] + r, p_S[1]),
        xytext=p_S,
        arrowprops=dict(arrowstyle="<->", color="C0", lw=0.8),
    )
    ax.text(p_S[0] + r / 2, p_S[1] - 1.0, f"{r:g} cm", color="C0", ha="center", va="top")
    ax.set(
        xlabel="x, anterior (cm)",
        ylabel="y, superior (cm)",
        title="Center-out reaching: the arm at S, the targets (thorax frame, sagittal plane)",
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=7.5)
    return _save(fig, "task_geometry.png")


def compute_floors(iterations: int | None = None) -> dict:
    """The floors of seed 0's execution network, Table II and the default (``exec_floor``)."""
    from neuromotor.analysis.floor import LevenbergMarquardt, exec_floor

    torch.set_num_threads(1)
    out = {
        "about": "exec_floor(0, init) with LevenbergMarquardt() defaults, written by "
        "scripts/make_docs_figures.py --floor",
        "machine": f"{platform.machine()}, {platform.system()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread",
        "date": time.strftime("%Y-%m-%d"),
    }
    for init in ("table2", "default"):
        opt = LevenbergMarquardt() if iterations is None else LevenbergMarquardt(iterations)
        r = exec_floor(0, init, optimizer=opt)
        out[init] = {
            k: r[k] for k in ("final_error_mm", "mean_error_mm", "iterations", "wall_time_s")
        }
        print(f"{init}: mean floor {r['mean_error_mm']:.4g} mm ({r['wall_time_s']:.0f} s)")
    FLOOR_JSON.parent.mkdir(parents=True, exist_ok=True)
    FLOOR_JSON.write_text(json.dumps(out, indent=1) + "\n")
    return out


def floor_figure() -> Path:
    d = json.loads(FLOOR_JSON.read_text())
    names = list(TARGET_NAMES)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    for k, (init, label, color) in enumerate(
        (
            ("table2", "Table II as written, ExecutionInit.table2()", "C3"),
            ("default", "the default, ExecutionInit.default()", "C0"),
        )
    ):
        e = np.asarray(d[init]["final_error_mm"])
        ax.bar(
            x + (k - 0.5) * 0.4,
            e,
            0.4,
            color=color,
            label=f"{label}: mean {d[init]['mean_error_mm']:.3g} mm",
        )
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.text(len(names) - 0.5, 1.15, "1 mm", ha="right", va="bottom", fontsize=8)
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{n} ({45 * i}°)" for i, n in enumerate(names)])
    ax.set(
        ylabel="best final hand error (mm)",
        title="Floor of the execution network per target (seed 0): best x_e(0) per target",
    )
    ax.set_ylim(1e-4, 500)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    return _save(fig, "floor_table2_vs_default.png")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--floor", action="store_true", help="recompute docs/data/floor_seed0.json")
    ap.add_argument("--floor-iterations", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    FIGURES.mkdir(parents=True, exist_ok=True)
    print("wrote", task_geometry_figure().relative_to(ROOT))
    if args.floor or not FLOOR_JSON.exists():
        compute_floors(args.floor_iterations)
    print("wrote", floor_figure().relative_to(ROOT))


if __name__ == "__main__":
    main()
