"""Cross-validation against OpenSim forward simulations with active muscles.

The saved cases (``data/<case>.csv``, OpenSim 4.6, written by ``generate_cases.py``) run in the
default suite; the ``opensim``-marked tests run the real simulator (skipped without the wheel).
The bound is the issue's: joint-angle RMS error over 0.3 s at most 2 deg with compliant tendons.

Two cases (``cocontraction``, ``raise_trilong``) take the shoulder across 56.3 deg, where
OpenSim's TRIlong path jumps by 3 mm (wrap switching) while OpenSim's torque, from the path's
force-based moment arm, carries no trace of the jump. A length fit that models the jump
(``GeometryFit(model_path_jumps=True)``) puts its step into ``r = -dL/dq`` and so adds a spurious
shoulder torque over the 50-60 deg cell; the ``no_jumps`` fit does not.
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
JUMP_CROSSING = {"cocontraction", "raise_trilong"}
SUBSTEP_CASES = {"flexors", "raise_trilong"}  # also run with 2 sub-steps (slower)
JOINT_COLUMNS = ("shoulder_elv_deg", "elbow_flexion_deg")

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
"""A case not saved in data/: moving start, shoulder 20 -> ~43 deg (clear of the TRIlong jump)."""


def _read_case(name: str) -> dict[str, np.ndarray]:
    with open(DATA / f"{name}.csv") as fh:
        header = fh.readline().strip().split(",")
    values = np.loadtxt(DATA / f"{name}.csv", delimiter=",", skiprows=1)
    return {c: values[:, j] for j, c in enumerate(header)}


def _arm(geometry: str, substeps: int = 1) -> Arm:
    # "jumps": the default fit (TRIlong's wrap jumps in its length, not in its moment arm);
    # "no_jumps": one polynomial for TRIlong
    fit = GeometryFit(model_path_jumps=geometry == "jumps")
    return Arm(tendon=CompliantTendon(), substeps=substeps, geometry=MuscleGeometry(fit=fit))


@pytest.fixture(scope="module")
def arms():
    return {
        ("jumps", 1): _arm("jumps"),
        ("no_jumps", 1): _arm("no_jumps"),
        ("no_jumps", 2): _arm("no_jumps", substeps=2),
    }


def _saved_case_params():
    params = []
    for name in CASES:
        configs = [("jumps", 1), ("no_jumps", 1)]
        configs += [("no_jumps", 2)] if name in SUBSTEP_CASES else []
        for geometry, substeps in configs:
            marks = ()
            params.append(
                pytest.param(
                    name, geometry, substeps, 2.0, marks=marks, id=f"{name}-{geometry}-x{substeps}"
                )
            )
    return params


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


@pytest.mark.parametrize("name, geometry, substeps, rms_deg", _saved_case_params())
def test_compliant_arm_matches_saved_opensim_case(
    arms, joint_rms, name, geometry, substeps, rms_deg
):
    # measured (shoulder / elbow, deg), jumps x1: flexors 0.04/0.14, extensors 0.06/0.05,
    # cocontraction 3.10/1.40, raise_trilong 3.06/2.03; no_jumps x1: 0.07/0.61, 0.67/0.68,
    # 0.42/0.17, 0.78/0.18 (x2 within 0.02 deg of x1)
    rms = joint_rms(arms[geometry, substeps], CASES[name], _read_case(name))
    assert max(rms) <= rms_deg, rms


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
    for col in JOINT_COLUMNS:
        np.testing.assert_allclose(ours[col], ref[col][:n], rtol=0, atol=1e-5)
    for name in passive["excitations"]:
        col = f"{name}_tendon_force_N"
        np.testing.assert_allclose(ours[col], ref[col][:n], rtol=1e-6, atol=1e-4)


@pytest.mark.opensim
@pytest.mark.parametrize("name, atol_deg", [("extensors", 1e-5)])
def test_fresh_opensim_run_matches_the_saved_case(opensim_forward, name, atol_deg):
    ours = opensim_forward(CASES[name])
    saved = _read_case(name)
    for col in JOINT_COLUMNS:
        np.testing.assert_allclose(ours[col], saved[col], rtol=0, atol=atol_deg)


@pytest.mark.opensim
@pytest.mark.parametrize("geometry, rms_deg", [("jumps", 2.0), ("no_jumps", 2.0)])
def test_compliant_arm_matches_a_fresh_opensim_case(
    opensim_forward, arms, joint_rms, geometry, rms_deg
):
    ref = opensim_forward(FRESH_CASE)
    rms = joint_rms(arms[geometry, 1], FRESH_CASE, ref)
    assert max(rms) <= rms_deg, rms
