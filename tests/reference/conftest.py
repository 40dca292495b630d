"""Shared pieces of the OpenSim cross-validation: the case table and the OpenSim forward run.

The cases live in ``data/active_cases.json``; ``data/<case>.csv`` holds OpenSim's output for
each (written by ``generate_cases.py``). ``run_opensim`` is the one place that drives OpenSim;
it is used by the ``opensim``-marked tests (fresh runs) and by the generator, and imports
``opensim`` only when called, so the default suite does not need the wheel.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

DATA_DIR = Path(__file__).with_name("data")
CASES_FILE = DATA_DIR / "active_cases.json"
MODEL_FILE = "mobl41_2dof_9musc_thelen.osim"
JOINTS = ("shoulder_elv", "elbow_flexion")


def load_cases() -> dict:
    """The case table: ``{"cases": {name: case}, ...}`` (see ``data/active_cases.json``)."""
    return json.loads(CASES_FILE.read_text())


def _set_coordinates(osim, model, state, q0_deg, qd0_degps) -> None:
    """Set the free coordinates and every coupled (dependent) one exactly from its coupler.

    ``Model.assemble`` would move the free coordinates by ~1e-5 rad; setting the dependent
    coordinates from the coupler functions (and their speeds from the chain rule) keeps the
    constraints satisfied with the free values exactly as given, like the reference generator.
    """
    coords = model.getCoordinateSet()
    for name, q, qd in zip(JOINTS, q0_deg, qd0_degps, strict=True):
        coords.get(name).setValue(state, math.radians(q), False)
        coords.get(name).setSpeedValue(state, math.radians(qd))
    first = osim.StdVectorInt()
    first.append(0)
    constraints = model.getConstraintSet()
    for i in range(constraints.getSize()):
        coupler = osim.CoordinateCouplerConstraint.safeDownCast(constraints.get(i))
        if coupler is None:
            continue
        scale = float(coupler.getPropertyByName("scale_factor").toString())
        f = coupler.getFunction()
        independent = coords.get(coupler.getIndependentCoordinateNames().get(0))
        x = osim.Vector(1, independent.getValue(state))
        dependent = coords.get(coupler.getDependentCoordinateName())
        dependent.setValue(state, scale * f.calcValue(x), False)
        dependent.setSpeedValue(
            state, scale * f.calcDerivative(first, x) * independent.getSpeedValue(state)
        )
    model.realizeVelocity(state)


def run_opensim(case: dict, model_path: str | None = None, accuracy: float = 1e-8) -> dict:
    """Forward-simulate the reduced OpenSim model for one case.

    Constant excitations through a ``PrescribedController``; joint angles and speeds set as in
    the case with the coupled coordinates consistent; every activation set to ``a0_all``; fibres
    at equilibrium (``equilibrateMuscles``); RungeKuttaMerson at ``accuracy``; a sample every
    ``dt_report`` s.

    Args:
        case: one entry of the case table (``excitations``, ``q0_deg``, ``qdot0_degps``,
            ``a0_all``, ``t_end``, ``dt_report``).
        model_path: the ``.osim`` file (the packaged reduced model by default).
        accuracy: integrator accuracy.

    Returns:
        Columns of ``thelen_forward_sim_passive.csv`` (time_s, joint angles in deg, speeds in
        deg/s, then per muscle activation, fibre length in m and tendon force in N).
    """
    import opensim as osim

    osim.Logger.removeFileSink()  # OpenSim would append to an opensim.log file
    osim.Logger.setLevelString("error")
    if model_path is None:
        from neuromotor.plant.data import data_path

        model_path = str(data_path(MODEL_FILE))
    model = osim.Model(model_path)
    muscles = model.getMuscles()
    names = [muscles.get(i).getName() for i in range(muscles.getSize())]
    unknown = set(case["excitations"]) - set(names)
    if unknown:
        raise ValueError(f"unknown muscle(s) {sorted(unknown)}; allowed: {names}")
    controller = osim.PrescribedController()
    for name in names:
        controller.addActuator(muscles.get(name))
        controller.prescribeControlForActuator(
            name, osim.Constant(float(case["excitations"].get(name, 0.0)))
        )
    model.addController(controller)
    state = model.initSystem()
    _set_coordinates(osim, model, state, case["q0_deg"], case["qdot0_degps"])
    for name in names:
        muscles.get(name).setActivation(state, float(case["a0_all"]))
    model.equilibrateMuscles(state)

    manager = osim.Manager(model)
    manager.setIntegratorMethod(osim.Manager.IntegratorMethod_RungeKuttaMerson)
    manager.setIntegratorAccuracy(accuracy)
    state.setTime(0.0)
    manager.initialize(state)
    coords = model.getCoordinateSet()
    n = int(round(case["t_end"] / case["dt_report"]))
    rows = []
    for k in range(n + 1):
        if k > 0:
            state = manager.integrate(k * case["dt_report"])
        model.realizeDynamics(state)
        row = [state.getTime()]
        row += [math.degrees(coords.get(j).getValue(state)) for j in JOINTS]
        row += [math.degrees(coords.get(j).getSpeedValue(state)) for j in JOINTS]
        for name in names:
            m = muscles.get(name)
            row += [m.getActivation(state), m.getFiberLength(state), m.getTendonForce(state)]
        rows.append(row)
    columns = ["time_s", "shoulder_elv_deg", "elbow_flexion_deg"]
    columns += ["shoulder_elv_speed_degps", "elbow_flexion_speed_degps"]
    for name in names:
        columns += [f"{name}_activation", f"{name}_fiber_length_m", f"{name}_tendon_force_N"]
    table = np.asarray(rows)
    return {c: table[:, j] for j, c in enumerate(columns)}


@pytest.fixture(scope="session")
def opensim_forward():
    """``run_opensim`` with results cached per case (skips when ``opensim`` is missing)."""
    pytest.importorskip("opensim")

    @cache
    def run(case_json: str) -> dict:
        return run_opensim(json.loads(case_json))

    return lambda case: run(json.dumps(case, sort_keys=True))


def joint_rms_deg(arm, case: dict, ref: dict) -> list[float]:
    """RMS of neuromotor - OpenSim joint angles (shoulder, elbow) over the reference samples, deg.

    Shared by the tests and ``generate_cases.py`` (which loads this file as a module).
    """
    import torch

    from neuromotor.simulation import constant_excitations, simulate
    from neuromotor.units import DEG

    traj = simulate(
        arm,
        [math.radians(x) for x in case["q0_deg"]],
        [math.radians(x) for x in case["qdot0_degps"]],
        case["a0_all"],
        constant_excitations(arm, case["excitations"]),
        case["t_end"],
        dtype=torch.float64,
    )
    t = traj.time_s.numpy()
    rms = []
    for j, col in enumerate(("shoulder_elv_deg", "elbow_flexion_deg")):
        ours = np.interp(ref["time_s"], t, traj.q[:, 0, j].numpy() / DEG)
        rms.append(float(np.sqrt(np.mean((ours - ref[col]) ** 2))))
    return rms


@pytest.fixture(scope="session")
def joint_rms():
    """``joint_rms_deg`` for the tests (conftest functions are not importable by name)."""
    return joint_rms_deg
