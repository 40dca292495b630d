"""Every shell block of docs/howto.md runs, and what the page says of the results holds.

The tests run the blocks in-process: each ``neuromotor ...`` line through
``neuromotor.cli.main`` (its ``> FILE`` redirection captured), the few other shell forms the
page uses (``VAR=$(python -c "...")``, ``cat > FILE <<'EOF'``, ``ls``, ``grep -A N``) by a small
interpreter that refuses anything else, so that the page stays testable. The default test runs
every line but the ones that do work (evaluate, generalize, train); the slow tests run them all,
in-process and in bash with a ``neuromotor`` command on the PATH, as a reader would. The Python
blocks of the page run in tests/test_docs_examples.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "howto.md"
_FENCE = re.compile(r"^```(\w*)\s*$")


def shell_blocks(text: str) -> list[str]:
    """The ```bash blocks of a Markdown text, in order."""
    blocks, body, lang = [], None, None
    for line in text.splitlines():
        m = _FENCE.match(line.strip())
        if body is None and m and m[1]:
            body, lang = [], m[1]
        elif body is not None and line.strip() == "```":
            if lang in ("bash", "sh", "shell"):
                blocks.append("\n".join(body))
            body = None
        elif body is not None:
            body.append(line)
    return blocks


def _expand(text: str, env: dict) -> str:
    return re.sub(r"\$(\w+)|\$\{(\w+)\}", lambda m: env[m[1] or m[2]], text)


def run_block(block: str, cwd: Path, env: dict, runs: bool = True) -> None:
    """Run one shell block of the page in-process (see the module docstring).

    ``runs=False`` skips the ``neuromotor`` lines that do work (all but ``--show-config``,
    ``--dry-run`` and ``simulate``, which take seconds).
    """
    from neuromotor.cli import main

    lines = iter(block.splitlines())
    for raw in lines:
        line = raw.split("  # ")[0].strip()
        if not line:
            continue
        if m := re.fullmatch(r'(\w+)=\$\(python -c "(.*)"\)', line):
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                exec(m[2], {})
            env[m[1]] = out.getvalue().strip()
        elif m := re.fullmatch(r"cat > (\S+) <<'EOF'", line):
            body = []
            for b in lines:
                if b == "EOF":
                    break
                body.append(b)
            (cwd / m[1]).write_text("\n".join(body) + "\n")
        elif line.startswith("ls "):
            for p in shlex.split(_expand(line[3:], env)):
                assert Path(p).exists(), f"ls: {p} does not exist"
        elif m := re.fullmatch(r"grep -A(\d+) (\S+) (\S+)", line):
            text = (cwd / m[3]).read_text()
            assert m[2] in text, f"grep: {m[2]!r} not in {m[3]}"
        elif line.startswith("neuromotor "):
            args = shlex.split(_expand(line[len("neuromotor ") :], env))
            quick = "--show-config" in args or "--dry-run" in args or args[:1] == ["simulate"]
            if not runs and not quick:
                continue
            target = None
            if ">" in args:
                i = args.index(">")
                args, target = args[:i], args[i + 1]
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                rc = main(args)
            assert rc == 0, f"`{line}` exited with {rc}"
            if target:
                (cwd / target).write_text(out.getvalue())
        else:
            raise AssertionError(f"howto.md shell line the test cannot run: {raw!r}")


def _check_configs(d: Path) -> None:
    """What the page says of the configurations its blocks print."""
    from neuromotor.units import DEG

    c = json.loads((d / "config.json").read_text())
    assert c["task"]["start_posture_rad"] == pytest.approx([48 * DEG, 88 * DEG])
    c2 = json.loads((d / "config2.json").read_text())
    assert c2["task"]["start_posture_rad"] == pytest.approx([48 * DEG, 88 * DEG], abs=1e-4)
    assert c2["task"]["radius_m"] == 0.10
    mine = json.loads((d / "mine.json").read_text())
    assert mine["learner"]["noise_draws"] == 32 and mine["learner"]["step"]["lr"] == 0.005
    assert mine["episodes"] == 200_000
    assert json.loads((d / "mine_seed3.json").read_text())["seed"] == 3
    # the simulation from the excitations file: 0.3 s reported every 2 ms
    rows = (d / "sim.csv").read_text().splitlines()
    assert len(rows) == 1 + 151 and rows[0].startswith("time_s,shoulder_elv_deg,elbow_flexion_deg")
    assert (d / "sim.png").stat().st_size > 10_000


def _check_results(d: Path) -> None:
    """What the page says of the files its blocks write."""
    _check_configs(d)
    ev = json.loads((d / "eval.json").read_text())
    assert len(ev["final_error_mm"]) == 3 and (d / "eval.png").stat().st_size > 10_000
    gen = json.loads((d / "gen" / "results.json").read_text())
    assert len(gen["targets"]) == 3
    m = json.loads((d / "runs" / "try" / "metrics.json").read_text())
    assert m["episodes"] == 264  # "one update ... = 264 episodes"
    assert (d / "runs" / "try" / "fig4_learning.png").exists()


def _run_page(d: Path, monkeypatch, runs: bool) -> None:
    blocks = shell_blocks(PAGE.read_text())
    assert len(blocks) == 6, "update this test when howto.md gains or loses a shell block"
    monkeypatch.chdir(d)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    torch.set_num_threads(1)
    env: dict = {}
    for block in blocks:
        run_block(block, d, env, runs=runs)


def test_howto_shell_blocks_configure(tmp_path, monkeypatch):
    """Every line of the shell blocks but the runs (evaluate, generalize, train): seconds."""
    _run_page(tmp_path, monkeypatch, runs=False)
    _check_configs(tmp_path)
    assert (tmp_path / "targets.csv").read_text().startswith("angle_deg,radius_m\n30,0.14\n")


@pytest.mark.slow
def test_howto_shell_blocks_run(tmp_path, monkeypatch):
    """Every line, the runs included (about 30 s on one thread)."""
    _run_page(tmp_path, monkeypatch, runs=True)
    _check_results(tmp_path)


def test_howto_claims(tmp_path, monkeypatch, capsys):
    from neuromotor.cli import main
    from neuromotor.learning.node_perturbation import NodePerturbationConfig
    from neuromotor.plant.kinematics import HandKinematics
    from neuromotor.task import CenterOutTask
    from neuromotor.units import DEG

    monkeypatch.chdir(tmp_path)
    task = CenterOutTask().bind(HandKinematics())
    assert task.start_hand(dtype=torch.float64).tolist() == pytest.approx([0.381, 0.074], abs=5e-4)
    assert task.joint_margin_rad == pytest.approx(5 * DEG)  # "at least 5° inside their ranges"
    rule = NodePerturbationConfig.default()  # an update: 520 episodes by default (glossary)
    assert task.n_targets * rule.noise_draws + task.n_targets == 520
    # an unreachable target is refused, naming it
    Path("far.csv").write_text("angle_deg,radius_m\n30,0.14\n45,0.6\n")
    from neuromotor.pretrained import run_dir

    args = ["evaluate", "--checkpoint", str(run_dir()), "--targets-file", "far.csv", "--out", "e"]
    assert main(args) == 2
    assert "target 1" in capsys.readouterr().err and not Path("e").exists()
    # a start posture with the circle out of reach is refused before any work starts
    assert main(["train", "--start-posture", "5", "100", "--show-config"]) == 2
    assert "outside" in capsys.readouterr().err
    # an unknown key names the key
    assert main(["train", "--set", "learner.nonsense=1", "--show-config"]) == 2
    assert "learner.nonsense" in capsys.readouterr().err
    # without CUDA, --device cuda stops with exit status 2 and says so
    if not torch.cuda.is_available():
        assert main(["reproduce", "--device", "cuda", "--out", "gpu"]) == 2
        assert "no cuda device is available" in capsys.readouterr().err and not Path("gpu").exists()


@pytest.mark.slow
def test_howto_shell_blocks_run_in_bash(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, cmd in (("neuromotor", "-m neuromotor"), ("python", "")):
        shim = bin_dir / name
        shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" {cmd} "$@"\n')
        shim.chmod(0o755)
    env = {
        **os.environ,
        "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
        "PYTHONPATH": str(ROOT),
        "MPLBACKEND": "Agg",
        "OMP_NUM_THREADS": "1",
    }
    for block in shell_blocks(PAGE.read_text()):
        script = "set -euo pipefail\n" + textwrap.dedent(block)
        r = subprocess.run(
            ["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr[-2000:]
    _check_results(tmp_path)
    assert math.isfinite(json.loads((tmp_path / "eval.json").read_text())["mean_error_mm"])
