"""`neuromotor simulate`: the CSV it writes and the one-line errors it gives."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from neuromotor.cli import main
from neuromotor.plant.data import read_csv


def _run(args, capsys):
    rc = main(["simulate", *args])
    return rc, capsys.readouterr()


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
