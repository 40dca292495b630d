"""Regenerate the saved OpenSim cases of ``data/`` and print neuromotor's errors against them.

Not imported by the tests. Needs the ``opensim`` wheel (``pip install -e ".[opensim]"``); run
from the repository root::

    python tests/reference/generate_cases.py            # write data/<case>.csv for every case
    python tests/reference/generate_cases.py --report   # also print the joint-angle RMS table
    python tests/reference/generate_cases.py --report --no-write   # table only, from saved CSVs

Each case of ``data/active_cases.json`` is simulated by ``run_opensim`` (``conftest.py``):
the packaged reduced model, constant excitations, fibres equilibrated at t = 0, RungeKuttaMerson
at accuracy 1e-8, a sample every 2 ms. The CSV has the columns of
``thelen_forward_sim_passive.csv``, 9 significant digits.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _conftest():
    spec = importlib.util.spec_from_file_location("_reference_conftest", HERE / "conftest.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_case_csv(table: dict, path: Path) -> None:
    """Write a column table with 9 significant digits."""
    columns = list(table)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for i in range(len(table[columns[0]])):
            w.writerow([f"{float(table[c][i]):.9g}" for c in columns])


def read_case_csv(path: Path) -> dict:
    """Read a saved case into a dict of float64 columns."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    data = np.asarray(rows[1:], dtype=np.float64)
    return {c: data[:, j] for j, c in enumerate(rows[0])}


def report(cases: dict) -> None:
    """Joint-angle RMS errors (shoulder / elbow, deg) of several arm configurations."""

    from neuromotor.plant import Arm, CompliantTendon, MuscleGeometry, RigidTendon
    from neuromotor.plant.geometry import GeometryFit

    no_jumps = MuscleGeometry(fit=GeometryFit(model_path_jumps=False))
    configs = {
        "compliant": Arm(tendon=CompliantTendon()),
        "compliant x2": Arm(tendon=CompliantTendon(), substeps=2),
        "rigid": Arm(tendon=RigidTendon()),
        "compliant, no jumps": Arm(tendon=CompliantTendon(), geometry=no_jumps),
        "compliant x2, no jumps": Arm(tendon=CompliantTendon(), substeps=2, geometry=no_jumps),
        "rigid, no jumps": Arm(tendon=RigidTendon(), geometry=no_jumps),
    }
    print("joint-angle RMS error vs OpenSim, shoulder / elbow, deg")
    print(f"{'config':<24}" + "".join(f"{name:>18}" for name in cases))
    for label, arm in configs.items():
        cells = []
        for name, case in cases.items():
            ref = read_case_csv(HERE / "data" / f"{name}.csv")
            rms = _conftest().joint_rms_deg(arm, case, ref)
            cells.append(f"{rms[0]:.2f} / {rms[1]:.2f}")
        print(f"{label:<24}" + "".join(f"{c:>18}" for c in cells), flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cases", nargs="*", help="case names (default: all)")
    p.add_argument("--report", action="store_true", help="print neuromotor's RMS errors")
    p.add_argument("--no-write", action="store_true", help="do not run OpenSim")
    args = p.parse_args(argv)
    conftest = _conftest()
    cases = conftest.load_cases()["cases"]
    unknown = [c for c in args.cases if c not in cases]
    if unknown:
        p.error(f"unknown case(s) {unknown}; allowed: {', '.join(cases)}")
    selected = {name: cases[name] for name in args.cases or cases}
    if not args.no_write:
        import opensim

        print(f"OpenSim {opensim.GetVersionAndDate()}")
        for name, case in selected.items():
            table = conftest.run_opensim(case)
            q = np.stack([table["shoulder_elv_deg"], table["elbow_flexion_deg"]], 1)
            if not np.isfinite(q).all():
                raise SystemExit(f"case {name}: OpenSim's integration failed (non-finite state)")
            write_case_csv(table, HERE / "data" / f"{name}.csv")
            lo, hi = q.min(0), q.max(0)
            print(
                f"{name}: shoulder {lo[0]:.1f}..{hi[0]:.1f} deg, elbow {lo[1]:.1f}..{hi[1]:.1f} "
                f"deg -> data/{name}.csv",
                flush=True,
            )
    if args.report:
        report(selected)
    return 0


if __name__ == "__main__":
    sys.exit(main())
