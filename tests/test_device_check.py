"""``benchmarks/device_check.sh`` runs end to end on the CPU with tiny sizes.

A test of the script, not of any figure: it checks that every part runs and writes its JSON, and
that the device-vs-CPU training comparison, with the CPU on both sides, finds no difference (same
seed, same result).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_device_check_runs_on_the_cpu(tmp_path):
    out = tmp_path / "check.json"
    env = {**os.environ, "PYTHON": sys.executable, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        ["bash", str(ROOT / "benchmarks/device_check.sh"), "--device", "cpu", "--tiny",
         "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    r = json.loads(out.read_text())
    assert r["tiny"] and r["machine"]["device"] == "cpu" and r["machine"]["torch_threads"] == 1
    parts = r["parts"]
    assert set(parts) == {"plant", "training", "device_vs_cpu", "search"}
    assert not [p for p in parts.values() if "error" in p]
    assert [e["batch"] for e in parts["plant"]["eager"]] == [1, 4]
    assert all(e["steps_per_s"] > 0 for e in parts["plant"]["eager"])
    assert set(parts["training"]) == {"node-perturbation cpu", "bptt cpu", "wall_time_s"}
    assert parts["training"]["node-perturbation cpu"]["episodes_per_update"] == 24
    cmp = parts["device_vs_cpu"]
    assert cmp["episodes"] == 48 and cmp["mean_error_difference_mm"] == 0.0
    assert cmp["max_target_difference_mm"] == 0.0
    assert parts["search"]["targets"] == 3 and parts["search"]["cpu"]["mean_error_mm"] > 0


@pytest.mark.slow
def test_device_check_refuses_a_missing_device(tmp_path):
    env = {**os.environ, "PYTHON": sys.executable, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        ["bash", str(ROOT / "benchmarks/device_check.sh"), "--device", "cuda:7", "--tiny",
         "--out", str(tmp_path / "x.json")],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and "--device 'cuda:7'" in proc.stderr
    assert not (tmp_path / "x.json").exists()
