"""`neuromotor simulate`: the CSV it writes and the one-line errors it gives."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from neuromotor.cli import main
from neuromotor.plant import RK4, Arm, CompliantTendon, RigidTendon, SemiImplicitEuler
from neuromotor.plant.data import read_csv
from neuromotor.simulation import constant_excitations, simulate, trajectory_table
from neuromotor.units import DEG


def _run(args, capsys):
    rc = main(["simulate", *args])
    return rc, capsys.readouterr()


def _read(path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        header = next(csv.reader(fh))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {c: data[:, j] for j, c in enumerate(header)}


def _library_table(arm, q0_deg, qd0_degps, duration_s, excitations=None):
    """What `simulate` should write, computed by the library (float64, every 2 ms)."""
    traj = simulate(
        arm,
        [v * DEG for v in q0_deg],
        [v * DEG for v in qd0_degps],
        0.05,
        constant_excitations(arm, excitations or {}),
        duration_s,
    )
    return trajectory_table(traj, arm.muscle_names, 2e-3, arm.dt)


def _assert_same_table(written, expected):
    assert list(written) == list(expected)
    for c in expected:  # the CSV holds 9 significant digits
        np.testing.assert_allclose(written[c], expected[c], rtol=6e-9, atol=1e-12, err_msg=c)


def test_writes_the_opensim_columns_plus_hand(tmp_path, capsys):
    out = tmp_path / "sim.csv"
    rc, _ = _run(
        [
            "--excitation",
            "BIClong=0.5",
            "--duration",
            "0.02",
            "--tendon",
            "rigid",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0
    with open(out) as fh:
        header = next(csv.reader(fh))
    reference = list(read_csv("thelen_forward_sim_passive.csv"))
    assert header == reference + ["hand_x_m", "hand_y_m"]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (11, len(header))  # 0..20 ms every 2 ms
    biclong = header.index("BIClong_activation")
    assert data[-1, biclong] > data[0, biclong]  # activation rises toward the excitation


def test_excitations_csv(tmp_path, capsys):
    exc = tmp_path / "exc.csv"
    exc.write_text("time_s,BRA,TRIlat\n0,0,0.2\n0.01,1,0.2\n")
    out = tmp_path / "sim.csv"
    rc, _ = _run(
        [
            "--excitations-csv",
            str(exc),
            "--duration",
            "0.01",
            "--report-every",
            "0.001",
            "--tendon",
            "rigid",
            "--out",
            str(out),
            "--plot",
            str(tmp_path / "p.png"),
        ],
        capsys,
    )
    assert rc == 0 and (tmp_path / "p.png").stat().st_size > 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--excitation", "BICEPS=0.5"], "unknown muscle 'BICEPS'"),
        (["--excitation", "BRA=1.5"], "must be in [0, 1]"),
        (["--excitation", "BRA"], "NAME=VALUE"),
        (["--q0", "150", "90"], "shoulder_elv = 150.0 deg is outside the joint range"),
        (["--q0", "50", "-5"], "elbow_flexion = -5.0 deg is outside the joint range"),
        (["--duration", "0"], "--duration must be positive"),
        (["--duration", "-1"], "--duration must be positive"),
        (["--dt", "0"], "--dt must be positive"),
        (["--a0", "2"], "--a0 must be in"),
        (["--report-every", "0.0015"], "multiple of dt"),
        (["--tendon", "elastic"], "invalid choice: 'elastic'"),
        (["--excitations-csv", "missing.csv"], "cannot read excitations CSV"),
    ],
)
def test_bad_input_is_one_clear_line(args, message, capsys, tmp_path):
    rc, captured = _run([*args, "--out", str(tmp_path / "x.csv")], capsys)
    assert rc == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err
    assert "Traceback" not in captured.err
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--excitation", "BRA=0.5", "--excitations-csv", "exc.csv"],
            "use either --excitation or --excitations-csv, not both",
        ),
        (["--substeps", "0"], "--substeps must be >= 1, got 0"),
        (["--substeps", "-2"], "--substeps must be >= 1, got -2"),
        (["--substeps", "1.5"], "argument --substeps: invalid int value: '1.5'"),
        (["--duration", "nan"], "argument --duration: expected a finite number, got 'nan'"),
        (["--qd0", "30", "inf"], "argument --qd0: expected a finite number, got 'inf'"),
        (["--qd0", "30"], "argument --qd0: expected 2 arguments"),
        (["--integrator", "euler"], "argument --integrator: invalid choice: 'euler' (choose from"),
    ],
)
def test_bad_option_combinations(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "exc.csv").write_text("time_s,BRA\n0,0.5\n")
    rc, captured = _run([*args, "--out", "out/x.csv", "--plot", "out/x.png"], capsys)
    assert rc == 2 and "Traceback" not in captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"neuromotor: error: {message}"), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exc.csv"]  # nothing written


# measured against thelen_forward_sim_passive.csv (the defaults: compliant tendon, semi-implicit
# Euler at dt = 1 ms, float64): joint-angle RMS 0.052 / 0.350 deg, joint-speed RMS up to 5.3
# deg/s (elbow), activation within 1.3e-4, fibre length within 0.28 mm (TRIlat), tendon force
# within 2.35 N (DELT1); the bounds are about 1.5 times these
PASSIVE_BOUNDS = {
    "deg": ("rms", 0.08, 0.53),
    "degps": ("rms", 8.0, 8.0),
    "activation": ("max", 2e-4),
    "fiber_length_m": ("max", 4.5e-4),
    "tendon_force_N": ("max", 3.5),
}


def test_default_run_reproduces_the_opensim_passive_simulation(tmp_path, capsys):
    """`simulate` with its defaults is OpenSim's packaged passive case: compare every column."""
    out = tmp_path / "passive.csv"
    rc, captured = _run(["--out", str(out)], capsys)
    assert rc == 0 and "151 rows, tendon=compliant" in captured.out
    sim, ref = _read(out), read_csv("thelen_forward_sim_passive.csv")
    np.testing.assert_allclose(sim["time_s"], ref["time_s"], rtol=0, atol=1e-12)
    for suffix, (kind, *bounds) in PASSIVE_BOUNDS.items():
        cols = [c for c in ref if c.endswith(suffix) and c != "time_s"]
        assert len(cols) == (2 if suffix in ("deg", "degps") else 9)
        for k, c in enumerate(cols):
            err = sim[c] - ref[c]
            value = np.sqrt(np.mean(err**2)) if kind == "rms" else np.abs(err).max()
            assert value <= bounds[min(k, len(bounds) - 1)], (c, value)


def test_rk4_substeps_and_tendon_reach_the_plant(tmp_path, capsys):
    out = tmp_path / "rk4.csv"
    args = ["--integrator", "rk4", "--substeps", "2", "--duration", "0.02", "--out", str(out)]
    rc, _ = _run([*args, "--excitation", "BIClong=0.6"], capsys)
    assert rc == 0
    rk4 = Arm(tendon=CompliantTendon(), integrator=RK4(), substeps=2)
    expected = _library_table(rk4, (40.0, 60.0), (0.0, 0.0), 0.02, {"BIClong": 0.6})
    _assert_same_table(_read(out), expected)
    euler = Arm(tendon=CompliantTendon(), integrator=SemiImplicitEuler(), substeps=1)
    other = _library_table(euler, (40.0, 60.0), (0.0, 0.0), 0.02, {"BIClong": 0.6})
    assert np.abs(other["elbow_flexion_deg"] - expected["elbow_flexion_deg"]).max() > 1e-6
    out = tmp_path / "rigid.csv"
    rc, _ = _run(["--tendon", "rigid", "--duration", "0.02", "--out", str(out)], capsys)
    assert rc == 0
    rigid = _library_table(Arm(tendon=RigidTendon()), (40.0, 60.0), (0.0, 0.0), 0.02)
    _assert_same_table(_read(out), rigid)


def test_initial_speeds_in_degrees_per_second(tmp_path, capsys):
    out = tmp_path / "qd0.csv"
    args = ["--q0", "20", "90", "--qd0", "30", "-60", "--duration", "0.02", "--out", str(out)]
    rc, _ = _run(args, capsys)
    assert rc == 0
    sim = _read(out)
    assert sim["shoulder_elv_speed_degps"][0] == pytest.approx(30.0, abs=1e-9)
    assert sim["elbow_flexion_speed_degps"][0] == pytest.approx(-60.0, abs=1e-9)
    expected = _library_table(Arm(tendon=CompliantTendon()), (20.0, 90.0), (30.0, -60.0), 0.02)
    _assert_same_table(sim, expected)
    # the joints move with those speeds at first: 2 ms at 30 and -60 deg/s
    assert sim["shoulder_elv_deg"][1] - 20.0 == pytest.approx(0.06, abs=0.01)
    assert sim["elbow_flexion_deg"][1] - 90.0 == pytest.approx(-0.12, abs=0.01)


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "needs a header"),
        ("t,BRA\n0,1\n", "no 'time_s' column"),
        ("time_s,FOO\n0,1\n", "unknown column(s) ['FOO']"),
        ("time_s,BRA\n0,abc\n", "non-numeric"),
        ("time_s,BRA\n0,1,2\n", "3 fields, expected 2"),
        ("time_s,BRA\n0,1\n0,1\n", "strictly increasing"),
        ("time_s,BRA\n0,1.2\n", "must be in [0, 1]"),
    ],
)
def test_malformed_excitations_csv(content, message, capsys, tmp_path):
    exc = tmp_path / "exc.csv"
    exc.write_text(content)
    rc, captured = _run(["--excitations-csv", str(exc), "--out", str(tmp_path / "x.csv")], capsys)
    assert rc == 2 and message in captured.err and len(captured.err.strip().splitlines()) == 1
