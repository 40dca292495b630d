"""Regenerate the figures and numbers of ``docs/validation.md`` from the library and its data.

Every figure compares the torch plant with the packaged OpenSim 4.6 / MoBL-ARMS 4.1 reference
files (``neuromotor/plant/data``); every number printed is the one quoted in the docs. The script
is deterministic (float64, no randomness, PNGs written without a timestamp) and takes well under a
minute on one thread::

    OMP_NUM_THREADS=1 python scripts/make_plant_figures.py            # figures + tables
    OMP_NUM_THREADS=1 python scripts/make_plant_figures.py --json n.json  # also the numbers

Figures written to ``--out`` (default ``docs/figures``):

- ``thelen_curves.png``: the four BIClong Thelen curves against OpenSim's tables, both sets.
- ``geometry_lengths.png``, ``geometry_length_residuals.png``, ``geometry_moment_arms.png``,
  ``trilong_path_jumps.png``: the fitted musculotendon lengths and moment arms against the
  OpenSim grid.
- ``skeleton.png``: mass-matrix entries and gravity torque against the OpenSim grid.
- ``kinematics.png``: the fitted hand COM and stick figure against the OpenSim grid.
- ``passive_simulation.png``: OpenSim's passive forward simulation, reproduced.
- ``static_equilibrium.png``: equilibrium tendon forces of the 9 muscles against OpenSim.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from neuromotor.plant import (  # noqa: E402
    RK4,
    Arm,
    CompliantTendon,
    HandKinematics,
    MuscleGeometry,
    RigidTendon,
    SemiImplicitEuler,
    Skeleton,
    ThelenCurves,
    ThelenMuscles,
)
from neuromotor.plant import curves as C  # noqa: E402
from neuromotor.plant.data import read_csv, read_json  # noqa: E402
from neuromotor.plant.geometry import GeometryFit  # noqa: E402
from neuromotor.units import DEG  # noqa: E402

F64 = torch.float64
CURVE_SETS = {
    "arm26params": ("reduced-model set", ThelenCurves.reduced_model()),
    "opensimdefaults": ("OpenSim-defaults set", ThelenCurves.opensim_defaults()),
}
SHOULDER_MUSCLES = ("DELT1", "DELT3", "TMIN", "PECM2")  # cross the shoulder only
BIARTICULAR = ("TRIlong", "BIClong")
OURS = dict(color="C0", lw=1.6)
OPENSIM = dict(color="k", marker="o", ms=3.5, ls="none", mfc="none", mew=0.9)

plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 110})


def _save(fig, out: Path, name: str) -> None:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110, metadata={"Software": None})  # no version stamp
    plt.close(fig)


def _t(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=F64)


# --------------------------------------------------------------------------- 1. curves
def _curve_abscissae(kind: str, c: ThelenCurves) -> np.ndarray:
    """The abscissae of OpenSim's printCurveToCSVFile (the file rounds them to 6 digits)."""
    i = np.arange(100.0)
    if kind == "FiberActiveForceLength":
        return i * 2.0 / 99.0
    e0 = (
        c.fiber_strain_at_max_isometric_force
        if kind == "FiberPassiveForceLength"
        else c.tendon_strain_at_max_isometric_force
    )
    return 1.0 - 0.1 * e0 + i * 1.2 * e0 / 99.0


def curves_figure(out: Path) -> dict:
    """BIClong's f_L, f_PE, f_T and f_V against OpenSim, both curve sets; max |error|."""
    errors = {}
    fig, axes = plt.subplots(2, 4, figsize=(13, 6))
    for row, (tag, (label, c)) in enumerate(CURVE_SETS.items()):
        err = {}
        length_curves = [
            ("FiberActiveForceLength", "f_L", "lceN", "fal", C.active_force_length, 0.0),
            ("FiberPassiveForceLength", "f_PE", "lceN", "fpe", C.passive_force_length, 0.0),
            ("TendonForceLength", "f_T", "ltN", "fse", C.tendon_force_length, 1.0),
        ]
        for col, (kind, sym, x_col, y_col, f, shift) in enumerate(length_curves):
            d = read_csv(f"thelen_BIClong_{tag}_{kind}.csv")
            x = _curve_abscissae(kind, c)
            if not np.allclose(x, d[x_col], rtol=1e-5):
                raise RuntimeError(f"{kind}: abscissae differ from the file")
            err[kind] = float(np.abs(f(_t(x - shift), c).numpy() - d[y_col]).max())
            xs = np.linspace(x.min(), x.max(), 400)
            ax = axes[row, col]
            ax.plot(xs, f(_t(xs - shift), c).numpy(), label="neuromotor", **OURS)
            ax.plot(d[x_col][::3], d[y_col][::3], label="OpenSim", **OPENSIM)
            xlabel = (
                "normalized tendon length l_T / l_slack" if shift else "fibre length l_M / l_opt"
            )
            ax.set(xlabel=xlabel, ylabel=f"{sym} (force / F0)", title=f"{sym}, {label}")
        d = read_csv(f"thelen_BIClong_{tag}_FiberForceVelocity.csv")
        v = np.tile(-1.2 + np.arange(100.0) * 2.4 / 99.0, 10)  # the file's abscissae
        fv = C.force_velocity(_t(v), _t(d["a"]), c).numpy()
        err["FiberForceVelocity"] = float(np.abs(fv - d["fv"]).max())
        ax = axes[row, 3]
        vs = np.linspace(-1.2, 1.2, 400)
        for k, a in enumerate((0.1, 0.5, 1.0)):
            sel = np.isclose(d["a"], a)
            ax.plot(
                vs,
                C.force_velocity(_t(vs), _t(np.full_like(vs, a)), c).numpy(),
                color=f"C{k}",
                lw=1.6,
                label=f"neuromotor, a = {a:g}",
            )
            ax.plot(d["dlceN"][sel][::4], d["fv"][sel][::4], **{**OPENSIM, "color": f"C{k}"})
        ax.plot([], [], label="OpenSim (markers)", **OPENSIM)
        ax.set(
            xlabel="fibre velocity v_M / (V_max l_opt)",
            ylabel="f_V (force / (a f_L F0))",
            title=f"f_V, {label}",
        )
        ax.legend(fontsize=7)
        axes[row, 0].legend(fontsize=8)
        errors[tag] = err
    _save(fig, out, "thelen_curves.png")
    return errors


# --------------------------------------------------------------------------- 2. geometry
def geometry_figures(out: Path) -> dict:
    """Lengths and moment arms vs the OpenSim grid, and TRIlong's two fits."""
    geom = MuscleGeometry().to(F64)
    d = read_csv("mobl41_grid_length_momentarm.csv")
    names = geom.muscle_names
    report = {
        m: {
            "length_max_abs_mm": e.length_max_abs_m * 1e3,
            "moment_arm_rms_mm": [r * 1e3 for r in e.moment_arm_rms_m],
        }
        for m, e in geom.fit_report().items()
    }
    # PECM2: OpenSim's computeMomentArm ("api") and -dL/dq ("fd") disagree; record by how much
    sel = d["muscle"] == "PECM2"
    report["PECM2"]["api_minus_fd_max_mm"] = float(
        np.abs(d["momentarm_shoulder_elv_m_api"][sel] - d["momentarm_shoulder_elv_m_fd"][sel]).max()
        * 1e3
    )
    dense = np.linspace(0.0, 1.0, 521)

    def primary(m: str) -> int:
        return 0 if m in SHOULDER_MUSCLES else 1

    def sweep(m: str, joint: int, other_deg: float):
        span = 120.0 if joint == 0 else 130.0
        x = dense * span
        q = np.zeros((x.size, 2))
        q[:, joint], q[:, 1 - joint] = x, other_deg
        L, R = geom.length_and_moment_arms(_t(q * DEG))
        j = names.index(m)
        return x, L[:, j].numpy(), R[:, j].numpy()

    def grid_line(m: str, joint: int, other_deg: float):
        other = "elbow_flexion_deg" if joint == 0 else "shoulder_elv_deg"
        s = (d["muscle"] == m) & (d[other] == other_deg)
        x = d["shoulder_elv_deg" if joint == 0 else "elbow_flexion_deg"][s]
        return x, s

    others = {0: (0.0, 60.0, 130.0), 1: (0.0, 60.0, 120.0)}
    joint_name = {0: "shoulder_elv", 1: "elbow_flexion"}

    # lengths: each muscle against the joint it mainly crosses; the other joint's angle shifts
    # the curve only for the two biarticular muscles (the OpenSim lengths are exactly
    # separable, L_MT = L_1(q1) + L_2(q2), and so are the moment arms)
    fig, axes = plt.subplots(3, 3, figsize=(12, 9.5))
    for ax, m in zip(axes.flat, names, strict=True):
        j = primary(m)
        for k, o in enumerate(others[j] if m in BIARTICULAR else others[j][1:2]):
            x, L, _ = sweep(m, j, o)
            ax.plot(x, L * 1e3, color=f"C{k}", lw=1.4, label=f"{joint_name[1 - j]} = {o:g} deg")
            xg, s = grid_line(m, j, o)
            ax.plot(xg, d["mtu_length_m"][s] * 1e3, **{**OPENSIM, "color": f"C{k}"})
        e = report[m]["length_max_abs_mm"]
        ax.set(
            xlabel=f"{joint_name[j]} (deg)",
            ylabel="L_MT (mm)",
            title=f"{m}: max |L - L_OpenSim| = {e:.3f} mm",
        )
        ax.legend(fontsize=7)
    fig.suptitle("Musculotendon lengths: fit (lines) vs OpenSim grid (markers)")
    _save(fig, out, "geometry_lengths.png")

    # length residuals on the whole grid
    fig, axes = plt.subplots(3, 3, figsize=(12, 9.5))
    q_grid = np.stack([d["shoulder_elv_deg"], d["elbow_flexion_deg"]], -1)
    with torch.no_grad():
        L_grid = geom.length(_t(q_grid * DEG)).numpy()
    for ax, m in zip(axes.flat, names, strict=True):
        s = d["muscle"] == m
        res = (L_grid[s, names.index(m)] - d["mtu_length_m"][s]) * 1e3
        lim = max(np.abs(res).max(), 1e-3)
        im = ax.scatter(
            q_grid[s, 0], q_grid[s, 1], c=res, cmap="RdBu_r", vmin=-lim, vmax=lim, s=28, marker="s"
        )
        fig.colorbar(im, ax=ax, label="L_fit - L_OpenSim (mm)")
        ax.set(xlabel="shoulder_elv (deg)", ylabel="elbow_flexion (deg)", title=m)
    fig.suptitle("Length residuals on the OpenSim grid (note each panel's own colour scale)")
    _save(fig, out, "geometry_length_residuals.png")

    # moment arms: every (muscle, joint) pair with a non-zero moment arm
    pairs = [(m, 0) for m in names if m not in ("TRIlat", "BRA", "BRD")]
    pairs += [(m, 1) for m in names if m not in SHOULDER_MUSCLES]
    fig, axes = plt.subplots(3, 4, figsize=(15, 10))
    for ax, (m, j) in zip(axes.flat, pairs, strict=False):
        col = f"momentarm_{joint_name[j]}_m_fd"
        o = others[j][1]
        x, _, R = sweep(m, j, o)
        ax.plot(x, R[:, j] * 1e3, label="fit, r = -dL_MT/dq", **OURS)
        xg, s = grid_line(m, j, o)
        ax.plot(xg, d[col][s] * 1e3, label="OpenSim -dL/dq (fd)", **OPENSIM)
        if m == "PECM2":
            api = d[f"momentarm_{joint_name[j]}_m_api"][s] * 1e3
            ax.plot(xg, api, "C3x", ms=5, label="OpenSim computeMomentArm")
        rms = report[m]["moment_arm_rms_mm"][j]
        ax.set(
            xlabel=f"{joint_name[j]} (deg)",
            ylabel=f"r_{joint_name[j]} (mm)",
            title=f"{m}, {joint_name[j]}: RMS {rms:.2f} mm",
        )
        ax.legend(fontsize=7)
    for ax in axes.flat[len(pairs) :]:
        ax.axis("off")
    axes.flat[-1].text(
        0.0,
        0.5,
        "Moment arms do not depend on the\nother joint's angle (OpenSim's nor\nthe fit's): "
        "shown at\nelbow_flexion = 60 deg (shoulder)\nand shoulder_elv = 60 deg (elbow).",
        transform=axes.flat[-1].transAxes,
        fontsize=10,
    )
    fig.suptitle("Moment arms: fit (lines) vs OpenSim grid (markers)")
    _save(fig, out, "geometry_moment_arms.png")

    # TRIlong: the default (the jumps in the length, not in the moment arm), the jumps in the
    # moment arm too (r = -dL/dq of the whole fit), and a single polynomial
    plain = MuscleGeometry(fit=GeometryFit(model_path_jumps=False)).to(F64)
    in_arm = MuscleGeometry(fit=GeometryFit(jump_in_moment_arm=True)).to(F64)
    e_plain = plain.fit_report()["TRIlong"]
    report["TRIlong_no_path_jumps"] = {
        "length_max_abs_mm": e_plain.length_max_abs_m * 1e3,
        "moment_arm_rms_mm": [r * 1e3 for r in e_plain.moment_arm_rms_m],
    }
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    x = dense * 120.0
    q = np.stack([x, np.full_like(x, 60.0)], -1) * DEG
    j = names.index("TRIlong")
    s = (d["muscle"] == "TRIlong") & (d["elbow_flexion_deg"] == 60.0)
    L0, _ = geom.length_and_moment_arms(_t(q))
    for model, label, color, ls in (
        (geom, "default: jumps in the length only", "C0", "-"),
        (in_arm, "jump_in_moment_arm=True", "C1", "--"),
        (plain, "model_path_jumps=False", "C3", "-"),
    ):
        L, R = model.length_and_moment_arms(_t(q))
        axes[0].plot(x, (L[:, j] - L0[:, j]).numpy() * 1e3, color=color, ls=ls, label=label)
        axes[1].plot(x, R[:, j, 0].numpy() * 1e3, color=color, ls=ls, label=label)
    q_s = np.stack([d["shoulder_elv_deg"][s], d["elbow_flexion_deg"][s]], -1) * DEG
    Lg0, _ = geom.length_and_moment_arms(_t(q_s))
    axes[0].plot(
        d["shoulder_elv_deg"][s],
        (d["mtu_length_m"][s] - Lg0[:, j].numpy()) * 1e3,
        label="OpenSim grid",
        **OPENSIM,
    )
    axes[1].plot(
        d["shoulder_elv_deg"][s],
        d["momentarm_shoulder_elv_m_fd"][s] * 1e3,
        label="OpenSim grid (fd)",
        **OPENSIM,
    )
    axes[0].set(
        xlabel="shoulder_elv (deg)",
        ylabel="L_MT - L_MT(default fit) (mm)",
        title="TRIlong length, residual from the default fit (elbow 60 deg)",
    )
    axes[1].set(
        xlabel="shoulder_elv (deg)",
        ylabel="r_shoulder_elv (mm)",
        title="TRIlong shoulder moment arm (elbow 60 deg)",
    )
    for ax in axes:
        ax.legend(fontsize=8)
        for a, b in ((50, 60), (90, 100)):
            ax.axvspan(a, b, color="0.85", zorder=0)
    for model, key in ((geom, "TRIlong_default"), (in_arm, "TRIlong_jump_in_moment_arm")):
        _, R = model.length_and_moment_arms(_t(q))
        r = R[:, j, 0].numpy() * 1e3
        for lo, hi in ((50, 60), (90, 100)):
            inside = (x >= lo) & (x <= hi)
            k = int(np.argmin(np.where(inside, r, np.inf)))
            report[f"{key}_min_moment_arm_{lo}_{hi}"] = {
                "min_moment_arm_mm": float(r[k]),
                "at_deg": x[k],
            }
    _save(fig, out, "trilong_path_jumps.png")
    return report


# --------------------------------------------------------------------------- 3. skeleton
def skeleton_figure(out: Path) -> dict:
    """M11, M12, M22 and the gravity torque G = -g against the OpenSim grid."""
    sk = Skeleton().to(F64)
    d = read_csv("mobl41_grid_dynamics_2dof.csv")
    x = np.linspace(0.0, 130.0, 261)
    panels = [
        ("M11", "M11 (kg m^2)", lambda M, G: M[:, 0, 0], d["M11"]),
        ("M12", "M12 = M21 (kg m^2)", lambda M, G: M[:, 0, 1], d["M12"]),
        ("M22 (a constant)", "M22 (kg m^2)", lambda M, G: M[:, 1, 1], d["M22"]),
        (
            "G_1, shoulder",
            "G_1 = -g_1 (N m)",
            lambda M, G: G[:, 0],
            -d["gravity_genforce_shoulder_Nm"],
        ),
        ("G_2, elbow", "G_2 = -g_2 (N m)", lambda M, G: G[:, 1], -d["gravity_genforce_elbow_Nm"]),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, (name, ylabel, f, ref) in zip(axes.flat, panels, strict=False):
        for k, sh in enumerate((0.0, 40.0, 80.0, 120.0)):
            q = _t(np.stack([np.full_like(x, sh), x], -1) * DEG)
            with torch.no_grad():
                val = f(sk.mass_matrix(q), sk.gravity(q)).numpy()
            ax.plot(x, val, color=f"C{k}", lw=1.4, label=f"shoulder_elv = {sh:g} deg")
            s = d["shoulder_elv_deg"] == sh
            ax.plot(d["elbow_flexion_deg"][s], ref[s], **{**OPENSIM, "color": f"C{k}"})
        ax.set(xlabel="elbow_flexion (deg)", ylabel=ylabel, title=name)
        ax.legend(fontsize=7)
    # M11 also grows with the shoulder angle (the shoulder girdle moves with elevation)
    ax = axes[1, 2]
    sh = np.linspace(0.0, 120.0, 241)
    for k, el in enumerate((0.0, 60.0, 130.0)):
        q = _t(np.stack([sh, np.full_like(sh, el)], -1) * DEG)
        with torch.no_grad():
            ax.plot(
                sh,
                sk.mass_matrix(q)[:, 0, 0].numpy(),
                color=f"C{k}",
                label=f"elbow_flexion = {el:g} deg",
            )
        s = d["elbow_flexion_deg"] == el
        ax.plot(d["shoulder_elv_deg"][s], d["M11"][s], **{**OPENSIM, "color": f"C{k}"})
    ax.set(xlabel="shoulder_elv (deg)", ylabel="M11 (kg m^2)", title="M11 along the shoulder angle")
    ax.legend(fontsize=7)
    fig.suptitle("Skeleton: fitted M(q) and G(q) (lines) vs OpenSim grid (markers)")
    _save(fig, out, "skeleton.png")
    rep = sk.fit_report()
    M11 = d["M11"]
    rep["M11_range_kgm2"] = [float(M11.min()), float(M11.max())]
    return rep


# --------------------------------------------------------------------------- 4. kinematics
def kinematics_figure(out: Path) -> dict:
    """Hand COM (the endpoint) and stick figure against the OpenSim grid, thorax frame."""
    kin = HandKinematics().to(F64)
    d = read_csv("mobl41_grid_kinematics_thorax_frame.csv")
    q = _t(np.stack([d["shoulder_elv_deg"], d["elbow_flexion_deg"]], -1) * DEG)
    with torch.no_grad():
        p = kin.position(q).numpy()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    ax = axes[0]
    ax.plot(d["hand_com_x"] * 100, d["hand_com_y"] * 100, label="OpenSim grid", **OPENSIM)
    ax.plot(p[:, 0] * 100, p[:, 1] * 100, "C0.", ms=3, label="fit")
    for k, qq in enumerate(((20.0, 30.0), (60.0, 90.0), (100.0, 120.0))):
        pts = kin.points(_t([qq]) * DEG)
        xy = np.stack([pts[n][0].numpy() for n in ("shoulder", "elbow", "wrist", "hand")]) * 100
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            "-o",
            color=f"C{k + 1}",
            ms=4,
            label=f"stick figure q = ({qq[0]:g}, {qq[1]:g}) deg",
        )
    ax.set(
        xlabel="x, anterior (cm)",
        ylabel="y, superior (cm)",
        title="Hand COM workspace (thorax frame)",
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7)
    err = np.linalg.norm(p - np.stack([d["hand_com_x"], d["hand_com_y"]], -1), axis=-1) * 1e6
    sc = axes[1].scatter(d["shoulder_elv_deg"], d["elbow_flexion_deg"], c=err, cmap="viridis")
    fig.colorbar(sc, ax=axes[1], label="|p_fit - p_OpenSim| (um)")
    axes[1].set(
        xlabel="shoulder_elv (deg)", ylabel="elbow_flexion (deg)", title="Hand COM fit error"
    )
    _save(fig, out, "kinematics.png")
    return {k: v * 1e3 for k, v in kin.fit_report().items()}  # mm


# --------------------------------------------------------------------------- 5. passive sim
PASSIVE_VARIANTS = {
    # label: (tendon, integrator, Arm substeps, in the figure)
    "compliant, semi-implicit Euler": (CompliantTendon(), SemiImplicitEuler(), 1, True),
    "compliant, semi-implicit Euler, substeps=2": (
        CompliantTendon(),
        SemiImplicitEuler(),
        2,
        False,
    ),
    "compliant, RK4, substeps=2": (CompliantTendon(), RK4(), 2, True),
    "compliant, RK4, substeps=1": (CompliantTendon(), RK4(), 1, False),
    "compliant, semi-implicit Euler, 1 fibre sub-step": (
        CompliantTendon(substeps=1),
        SemiImplicitEuler(),
        1,
        False,
    ),
    "rigid, semi-implicit Euler": (RigidTendon(), SemiImplicitEuler(), 1, True),
}


def passive_simulation_figure(out: Path) -> dict:
    """OpenSim's 0.3 s passive forward simulation, reproduced at dt = 1 ms."""
    case = read_json("thelen_forward_sim_cases.json")["cases"]["passive"]
    ref = read_csv("thelen_forward_sim_passive.csv")
    t_ref = ref["time_s"]
    results, trajs = {}, {}
    for label, (tendon, integrator, substeps, _) in PASSIVE_VARIANTS.items():
        arm = Arm(tendon=tendon, integrator=integrator, substeps=substeps).to(F64)
        q0 = _t([case["q0_deg"]]) * DEG
        state = arm.rest_state(q0, case["a0_all"])
        u = torch.zeros(int(round(case["t_end"] / arm.dt)), 1, arm.n_muscles, dtype=F64)
        with torch.no_grad():
            traj = arm.rollout(state, u)
        t = traj.time_s.numpy()
        q = np.stack([np.interp(t_ref, t, traj.q[:, 0, j].numpy() / DEG) for j in (0, 1)], -1)
        ref_q = np.stack([ref["shoulder_elv_deg"], ref["elbow_flexion_deg"]], -1)
        F = np.stack(
            [np.interp(t_ref, t, traj.tendon_force_N[:, 0, j].numpy()) for j in range(9)], -1
        )
        ref_F = np.stack([ref[f"{m}_tendon_force_N"] for m in arm.muscle_names], -1)
        results[label] = {
            "rms_deg": np.sqrt(((q - ref_q) ** 2).mean(0)).tolist(),
            "max_abs_deg": np.abs(q - ref_q).max(0).tolist(),
            "tendon_force_max_abs_N": float(np.abs(F - ref_F).max()),
        }
        trajs[label] = (q, F, np.interp(t_ref, t, traj.activation[:, 0, 0].numpy()))
        names = arm.muscle_names

    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    styles = ["C0", "C2", "C3"]
    shown = [k for k, v in PASSIVE_VARIANTS.items() if v[3]]
    for j, col in enumerate(("shoulder_elv_deg", "elbow_flexion_deg")):
        ax = axes[0, j]
        ax.plot(t_ref, ref[col], "k-", lw=3.0, alpha=0.35, label="OpenSim (RK-Merson, 1e-8)")
        for color, label in zip(styles, shown, strict=True):
            rms = results[label]["rms_deg"][j]
            ax.plot(
                t_ref,
                trajs[label][0][:, j],
                color=color,
                lw=1.3,
                label=f"{label} (RMS {rms:.2f} deg)",
            )
        ax.set(xlabel="time (s)", ylabel=f"{col[:-4]} (deg)", title=col[:-4])
        ax.legend(fontsize=7)
    ax = axes[1, 0]
    label = shown[0]
    for k, m in enumerate(("TRIlong", "BIClong", "BRA", "DELT1", "PECM2")):
        j = names.index(m)
        ax.plot(t_ref, ref[f"{m}_tendon_force_N"], color=f"C{k}", lw=3.0, alpha=0.35)
        ax.plot(t_ref, trajs[label][1][:, j], color=f"C{k}", lw=1.2, label=m)
    ax.plot([], [], "k-", lw=3.0, alpha=0.35, label="OpenSim (thick)")
    ax.set(xlabel="time (s)", ylabel="tendon force (N)", title=f"Tendon forces: {label}")
    ax.legend(fontsize=7, ncol=2)
    ax = axes[1, 1]
    ax.plot(t_ref, ref["DELT1_activation"], "k-", lw=3.0, alpha=0.35, label="OpenSim")
    ax.plot(t_ref, trajs[label][2], "C0", lw=1.3, label="neuromotor")
    ax.axhline(0.01, color="0.5", ls=":", label="a_min = 0.01")
    ax.set(
        xlabel="time (s)",
        ylabel="activation",
        title="Activation, u = 0 from a = 0.05 (every muscle)",
    )
    ax.legend(fontsize=8)
    fig.suptitle("Passive forward simulation from q = (40, 60) deg, a = 0.05, u = 0, dt = 1 ms")
    _save(fig, out, "passive_simulation.png")
    return results


# --------------------------------------------------------------------------- 6. equilibrium
def equilibrium_figure(out: Path) -> dict:
    """Static equilibrium tendon forces of all 9 muscles vs OpenSim's equilibrateMuscles."""
    muscles = ThelenMuscles().to(F64)
    geom = MuscleGeometry().to(F64)
    tendon = CompliantTendon()
    d = read_csv("thelen_static_equilibrium_9musc.csv")
    e = {k: v.reshape(-1, 9) for k, v in d.items() if k != "muscle"}
    a = _t(e["activation"])
    zero = torch.zeros_like(a)
    f_ref = e["tendon_force_N"]
    out_rep = {}
    # (i) OpenSim's path lengths: the muscle model alone; (ii) our fitted L_MT(q): end to end
    q = _t(np.stack([e["shoulder_elv_deg"][:, 0], e["elbow_flexion_deg"][:, 0]], -1) * DEG)
    with torch.no_grad():
        l_fit = geom.length(q)
    forces = {}
    for key, l_mt in (("opensim_path_length", _t(e["mtu_length_m"])), ("fitted_geometry", l_fit)):
        with torch.no_grad():
            l_m = tendon.initial_fiber_length(muscles, a, l_mt, zero)
            f = tendon.forces(muscles, a, l_m, l_mt, zero).tendon_force_N.numpy()
        forces[key] = f
        err = np.abs(f - f_ref)
        tol = np.maximum(0.01 * np.abs(f_ref), 0.5)
        out_rep[key] = {
            "max_abs_N": float(err.max()),
            "max_rel_above_10N": float((err / f_ref)[f_ref > 10].max()),
            "fraction_within_1pct_or_0p5N": float((err <= tol).mean()),
            "worst_error_over_tolerance": float((err / tol).max()),
        }
        if key == "opensim_path_length":
            out_rep[key]["fiber_length_max_abs_um"] = float(
                np.abs(l_m.numpy() - e["fiber_length_m"]).max() * 1e6
            )
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    ax = axes[0]
    lim = [0.05, 2000]
    ax.plot(lim, lim, "k-", lw=0.8, alpha=0.5)
    for j, m in enumerate(muscles.names):
        ax.plot(f_ref[:, j], forces["opensim_path_length"][:, j], ".", ms=4, color=f"C{j}", label=m)
    ax.set(
        xscale="log",
        yscale="log",
        xlim=lim,
        ylim=lim,
        xlabel="OpenSim tendon force (N)",
        ylabel="neuromotor tendon force (N)",
        title="Equilibrium tendon force (OpenSim path lengths)",
    )
    ax.legend(fontsize=7, ncol=3)
    ax = axes[1]
    for key, marker, label in (
        ("opensim_path_length", "o", "OpenSim path lengths"),
        ("fitted_geometry", "x", "fitted L_MT(q)"),
    ):
        err = np.abs(forces[key] - f_ref)
        ax.plot(f_ref.ravel(), err.ravel() + 1e-9, marker, ms=3, ls="none", label=label, mfc="none")
    fr = np.logspace(-1.5, 3.3, 200)
    ax.plot(fr, np.maximum(0.01 * fr, 0.5), "k--", lw=1, label="tolerance max(1%, 0.5 N)")
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="OpenSim tendon force (N)",
        ylabel="|error| (N)",
        title="Error (1e-9 N added for the log scale)",
    )
    ax.legend(fontsize=8)
    _save(fig, out, "static_equilibrium.png")
    return out_rep


# --------------------------------------------------------------------------- main
def _print_tables(numbers: dict) -> None:
    print("\n## curves: max |ours - OpenSim| over the table")
    for tag, err in numbers["curves"].items():
        print(f"  {tag}: " + ", ".join(f"{k} {v:.1e}" for k, v in err.items()))
    print("\n## geometry (mm): length max abs | moment-arm RMS shoulder, elbow")
    for m, r in numbers["geometry"].items():
        if "length_max_abs_mm" in r:
            rms = r["moment_arm_rms_mm"]
            print(f"  {m:22s} {r['length_max_abs_mm']:.3f} | {rms[0]:.3f}, {rms[1]:.3f}")
        else:
            print(f"  {m:22s} {r}")
    print("\n## skeleton:", {k: v for k, v in numbers["skeleton"].items()})
    print("\n## kinematics, max point error (mm):", numbers["kinematics"])
    print("\n## passive simulation: RMS (deg) shoulder/elbow | max (deg) | max tendon-force (N)")
    for label, r in numbers["passive_simulation"].items():
        rms, mx = r["rms_deg"], r["max_abs_deg"]
        print(
            f"  {label:52s} {rms[0]:.2f}/{rms[1]:.2f} | {mx[0]:.2f}/{mx[1]:.2f} | "
            f"{r['tendon_force_max_abs_N']:.1f}"
        )
    print("\n## static equilibrium:", json.dumps(numbers["static_equilibrium"], indent=1))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/figures", help="figure folder")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    numbers = {
        "curves": curves_figure(out),
        "geometry": geometry_figures(out),
        "skeleton": skeleton_figure(out),
        "kinematics": kinematics_figure(out),
        "static_equilibrium": equilibrium_figure(out),
        "passive_simulation": passive_simulation_figure(out),
    }
    _print_tables(numbers)
    if args.json:
        Path(args.json).write_text(json.dumps(numbers, indent=1, default=float) + "\n")
    return numbers


if __name__ == "__main__":
    main()
