"""Cross-validation against OpenSim forward simulations with active muscles.

The saved cases (``data/<case>.csv``, OpenSim 4.6, written by ``generate_cases.py``) run in the
default suite; the ``opensim``-marked tests run the real simulator (skipped without the wheel).
The project's goal is a joint-angle RMS error over 0.3 s of at most 2 deg with compliant
tendons; the bounds here are per case and joint, 1.5 times what was measured.

Two cases (``cocontraction``, ``raise_trilong``) take the shoulder across 56.3 deg, where
OpenSim's TRIlong path length jumps by 3 mm (wrap switching) while OpenSim's torque, from the
path's force-based moment arm, carries no trace of the jump. The default fit
(``GeometryFit()``: the jump in the length, ``jump_in_moment_arm=False``) does the same; with
``jump_in_moment_arm=True`` the jump's smooth step enters ``r = -dL/dq`` and adds a spurious
shoulder torque over the 50-60 deg cell, which costs about 3 deg RMS in those two cases
(docs/deviations.md). ``no_jumps`` is one polynomial for TRIlong's length
(``GeometryFit(model_path_jumps=False)``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from neuromotor.plant import Arm, CompliantTendon, MuscleGeometry
from neuromotor.plant.data import read_csv, read_json
from neuromotor.plant.geometry import GeometryFit

DATA = Path(__file__).with_name("data")
CASES = json.loads((DATA / "active_cases.json").read_text())["cases"]
JUMP_CROSSING = ("cocontraction", "raise_trilong")  # cross TRIlong's jump at 56.3 deg
SUBSTEP_CASES = ("flexors", "raise_trilong")  # also run with 2 sub-steps (slower)
JOINT_COLUMNS = ("shoulder_elv_deg", "elbow_flexion_deg")
GEOMETRIES = {
    "default": GeometryFit(),
    "no_jumps": GeometryFit(model_path_jumps=False),
    "jump_in_moment_arm": GeometryFit(jump_in_moment_arm=True),
}

MEASURED_RMS_DEG = {
    ("flexors", "default", 1): (0.036, 0.138),
    ("extensors", "default", 1): (0.062, 0.052),
    ("cocontraction", "default", 1): (0.412, 0.331),
    ("raise_trilong", "default", 1): (0.071, 0.472),
    ("flexors", "default", 2): (0.040, 0.041),
    ("raise_trilong", "default", 2): (0.060, 0.471),
    ("flexors", "no_jumps", 1): (0.068, 0.610),
    ("extensors", "no_jumps", 1): (0.670, 0.677),
    ("cocontraction", "no_jumps", 1): (0.419, 0.170),
    ("raise_trilong", "no_jumps", 1): (0.777, 0.183),
}
"""Joint-angle RMS error (shoulder, elbow), deg, of the compliant arm (float64, dt = 1 ms,
semi-implicit Euler with 1 or 2 sub-steps) against each case. Measured against fresh OpenSim 4.6
runs of the cases (within 1.2e-6 deg of the saved CSVs) on the project's 2-core VM; the saved
cases give the same numbers. The bounds of the tests are 1.5 times these."""

RMS_FACTOR = 1.5

JUMP_IN_MOMENT_ARM_SHOULDER_RMS_DEG = {"cocontraction": 3.102, "raise_trilong": 3.064}
"""Measured as above with ``GeometryFit(jump_in_moment_arm=True)``: the reason for the default."""

FRESH_CASE = {
    "excitations": {
        "DELT1": 0.4,
        "DELT3": 0.2,
        "PECM2": 0.2,
        "TMIN": 0.2,
        "TRIlat": 0.2,
        "BRA": 0.3,
        "BRD": 0.1,
    },
    "q0_deg": [20.0, 90.0],
    "qdot0_degps": [30.0, -60.0],
    "a0_all": 0.05,
    "t_end": 0.3,
    "dt_report": 0.002,
}
"""A case not saved in data/: moving start, shoulder 20 -> 40.9 deg (clear of the TRIlong jump)."""


def _read_case_file(path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    values = np.loadtxt(path, delimiter=",", skiprows=1)
    return {c: values[:, j] for j, c in enumerate(header)}


def _read_case(name: str) -> dict[str, np.ndarray]:
    return _read_case_file(DATA / f"{name}.csv")


def _arm(geometry: str, substeps: int = 1) -> Arm:
    fit = GEOMETRIES[geometry]
    return Arm(tendon=CompliantTendon(), substeps=substeps, geometry=MuscleGeometry(fit=fit))


@pytest.fixture(scope="module")
def arms():
    return {key: _arm(*key) for key in {(g, s) for _, g, s in MEASURED_RMS_DEG}}


def test_the_measured_table_covers_the_cases():
    assert set(CASES) == {"flexors", "extensors", "cocontraction", "raise_trilong"}
    for name in CASES:
        for geometry in ("default", "no_jumps"):
            assert (name, geometry, 1) in MEASURED_RMS_DEG
    assert {n for n, _, s in MEASURED_RMS_DEG if s == 2} == set(SUBSTEP_CASES)
    # the two cases that cross TRIlong's jump reach shoulder_elv 56.3 deg, the others do not
    for name in CASES:
        crosses = _read_case(name)["shoulder_elv_deg"].max() > 56.3
        assert crosses == (name in JUMP_CROSSING), name


# ------------------------------------------------------------------ saved cases (default suite)
@pytest.mark.parametrize("name", list(CASES))
def test_saved_cases_stay_where_the_geometry_is_fitted(name):
    # no joint limits in the reduced OpenSim model: a case that leaves the grid's range compares
    # neuromotor's limit torques with nothing
    ref = _read_case(name)
    assert len(ref["time_s"]) == round(CASES[name]["t_end"] / CASES[name]["dt_report"]) + 1
    for col, hi in zip(JOINT_COLUMNS, (120.0, 130.0), strict=True):
        assert np.isfinite(ref[col]).all()
        assert 0.0 < ref[col].min() and ref[col].max() < hi, (col, ref[col].min(), ref[col].max())


@pytest.mark.parametrize(
    "name, geometry, substeps",
    list(MEASURED_RMS_DEG),
    ids=[f"{n}-{g}-x{s}" for n, g, s in MEASURED_RMS_DEG],
)
def test_compliant_arm_matches_saved_opensim_case(arms, joint_rms, name, geometry, substeps):
    rms = joint_rms(arms[geometry, substeps], CASES[name], _read_case(name))
    bound = [RMS_FACTOR * m for m in MEASURED_RMS_DEG[name, geometry, substeps]]
    assert rms[0] <= bound[0] and rms[1] <= bound[1], (rms, bound)
    assert max(rms) <= 2.0  # the project's goal


@pytest.mark.parametrize("name", JUMP_CROSSING)
def test_the_jump_in_the_moment_arm_misses_the_crossing_cases(joint_rms, name):
    """Why ``jump_in_moment_arm=False`` is the default: with the jump in r, about 3 deg."""
    rms = joint_rms(_arm("jump_in_moment_arm"), CASES[name], _read_case(name))
    measured = JUMP_IN_MOMENT_ARM_SHOULDER_RMS_DEG[name]
    assert measured / RMS_FACTOR <= rms[0] <= RMS_FACTOR * measured, rms
    assert rms[0] > 5 * MEASURED_RMS_DEG[name, "default", 1][0]


# ------------------------------------------------------------------ the real simulator
@pytest.mark.opensim
def test_opensim_setup_reproduces_the_packaged_passive_case(opensim_forward):
    # the same set-up as the packaged reference (coupled coordinates, activation, equilibrium,
    # integrator) gives the same numbers; first 0.1 s only, to keep the test short
    passive = read_json("thelen_forward_sim_cases.json")["cases"]["passive"]
    case = {
        "excitations": passive["excitations"],
        "q0_deg": passive["q0_deg"],
        "qdot0_degps": passive["qdot0"],
        "a0_all": passive["a0_all"],
        "t_end": 0.1,
        "dt_report": passive["dt_report"],
    }
    ours = opensim_forward(case)
    ref = read_csv("thelen_forward_sim_passive.csv")
    n = len(ours["time_s"])
    # measured: 5.0e-7 deg and 4.4e-6 N (the packaged table's print precision)
    for col in JOINT_COLUMNS:
        np.testing.assert_allclose(ours[col], ref[col][:n], rtol=0, atol=1e-6)
    for name in passive["excitations"]:
        col = f"{name}_tendon_force_N"
        np.testing.assert_allclose(ours[col], ref[col][:n], rtol=0, atol=1e-5)


@pytest.mark.opensim
@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("atol_deg", [2.5e-6])  # measured: 1.1e-6 deg (flexors), 5e-7 others
def test_fresh_opensim_run_matches_the_saved_case(opensim_forward, name, atol_deg):
    ours = opensim_forward(CASES[name])
    saved = _read_case(name)
    for col in JOINT_COLUMNS:
        np.testing.assert_allclose(ours[col], saved[col], rtol=0, atol=atol_deg)


@pytest.mark.opensim
@pytest.mark.parametrize(
    "geometry, measured_deg", [("default", (0.974, 0.273)), ("no_jumps", (0.594, 0.582))]
)  # measured as MEASURED_RMS_DEG (shoulder 20 -> 40.9 deg, elbow 89.1-93.6 deg)
def test_compliant_arm_matches_a_fresh_opensim_case(
    opensim_forward, arms, joint_rms, geometry, measured_deg
):
    ref = opensim_forward(FRESH_CASE)
    rms = joint_rms(arms[geometry, 1], FRESH_CASE, ref)
    assert all(r <= RMS_FACTOR * m for r, m in zip(rms, measured_deg, strict=True)), rms


@pytest.mark.opensim
def test_simulate_command_matches_a_fresh_opensim_case(opensim_forward, tmp_path, capsys):
    """`neuromotor simulate` with the fresh case's settings (a moving start) against OpenSim."""
    from neuromotor.cli import main

    out = tmp_path / "sim.csv"
    args = ["simulate", "--q0", *map(str, FRESH_CASE["q0_deg"])]
    args += ["--qd0", *map(str, FRESH_CASE["qdot0_degps"]), "--a0", str(FRESH_CASE["a0_all"])]
    for name, value in FRESH_CASE["excitations"].items():
        args += ["--excitation", f"{name}={value}"]
    assert main([*args, "--duration", str(FRESH_CASE["t_end"]), "--out", str(out)]) == 0
    capsys.readouterr()
    sim = _read_case_file(out)
    ref = opensim_forward(FRESH_CASE)
    np.testing.assert_allclose(sim["time_s"], ref["time_s"], rtol=0, atol=1e-12)
    measured = (0.974, 0.273)  # as test_compliant_arm_matches_a_fresh_opensim_case, default
    for col, m in zip(JOINT_COLUMNS, measured, strict=True):
        assert np.sqrt(np.mean((sim[col] - ref[col]) ** 2)) <= RMS_FACTOR * m, col
