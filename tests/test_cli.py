"""`neuromotor train`, `evaluate`, `exec-floor` and `fault-tolerance` through ``cli.main``.

Every bad input exits with status 2 and one line on stderr that names the value, with no
traceback and nothing written; one tiny call of each command succeeds. Calls that need a trained
network use the shipped run (``neuromotor.pretrained.run_dir()``). `simulate` has its own file
(``test_cli_simulate.py``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil

import pytest
import torch

from neuromotor import pretrained
from neuromotor.cli import main

PRETRAINED = pretrained.run_dir()


def _call(args, capsys):
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr()


def _assert_one_line_error(rc, captured, *needles):
    assert rc == 2, captured
    assert "Traceback" not in captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("neuromotor: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def _tree(path):
    """Relative paths and contents' hashes of every file under ``path``."""
    return {
        p.relative_to(path).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


# ---------------------------------------------------------------------------- train
@pytest.mark.parametrize(
    "args, needles",
    [
        (["--episodes", "0"], ["--episodes", "expected a positive integer, got '0'"]),
        (["--episodes", "1.5"], ["--episodes", "'1.5'"]),
        (["--seed", "-1"], ["--seed", "expected a non-negative integer, got '-1'"]),
        (["--method", "hebbian"], ["--method", "invalid choice: 'hebbian'"]),
        (["--network", "three-rnn"], ["--network", "invalid choice: 'three-rnn'"]),
        (["--threads", "0"], ["--threads", "'0'"]),
    ],
)
def test_train_bad_input(args, needles, tmp_path, capsys):
    rc, captured = _call(["train", *args, "--out", tmp_path / "run"], capsys)
    _assert_one_line_error(rc, captured, *needles)
    assert list(tmp_path.iterdir()) == []


def test_train_needs_an_out_or_a_resume(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, captured = _call(["train", "--episodes", "8"], capsys)
    _assert_one_line_error(rc, captured, "--out DIR is required")
    assert list(tmp_path.iterdir()) == []


def test_train_resume_of_a_missing_run(tmp_path, capsys):
    missing = tmp_path / "nothing-here"
    rc, captured = _call(["train", "--resume", missing], capsys)
    _assert_one_line_error(rc, captured, "no checkpoint at", str(missing))
    assert list(tmp_path.iterdir()) == []


def test_train_resume_with_another_out(tmp_path, capsys):
    rc, captured = _call(["train", "--resume", PRETRAINED, "--out", tmp_path / "b"], capsys)
    _assert_one_line_error(rc, captured, "--resume DIR continues DIR")
    assert list(tmp_path.iterdir()) == []


def test_train_resume_of_the_slim_shipped_run_changes_nothing(tmp_path, capsys):
    run = tmp_path / "shipped"
    shutil.copytree(PRETRAINED, run)
    before = _tree(run)
    rc, captured = _call(["train", "--resume", run, "--no-progress"], capsys)
    _assert_one_line_error(rc, captured, "holds weights only", str(run))
    assert _tree(run) == before


def test_train_tiny_run(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--method", "bptt", "--episodes", "8", "--seed", "1", "--out", out]
    # no plant compilation (~30 s) and no floor: a tiny run
    args += ["--set", "compile_plant=false", "--set", "floor_iterations=0"]
    rc, captured = _call([*args, "--no-progress"], capsys)
    assert rc == 0, captured.err
    assert (
        "method=bptt network=two-rnn task=paper seed=1 episodes=8 threads=1 device=cpu"
        in captured.out
    )
    summary = json.loads(captured.out.strip().splitlines()[-1])
    metrics = json.loads((out / "metrics.json").read_text())
    assert summary["seed"] == 1 and summary["episodes"] == metrics["episodes"] == 8
    assert summary["mean_error_mm"] == metrics["mean_error_mm"]
    assert metrics["method"] == "bptt" and len(metrics["final_error_mm"]) == 8
    assert (out / "checkpoint.pt").is_file()
    # a second call into the same directory is refused, and leaves the run as it was
    before = _tree(out)
    rc, captured = _call([*args, "--no-progress"], capsys)
    _assert_one_line_error(rc, captured, "exists: resume it or choose another directory")
    assert _tree(out) == before


# ---------------------------------------------------------------------------- evaluate
def _targets(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "content, needles",
    [
        (None, ["does not exist"]),
        ("", ["is empty"]),
        ("x,y\n0.3,0.1\n", ["has columns ['x', 'y']", "'x_m,y_m' or 'angle_deg,radius_m'"]),
        ("x_m,y_m\n", ["has a header but no targets"]),
        ("x_m,y_m\n0.3,abc\n", ["line 2", "is not two numbers"]),
        ("x_m,y_m\n0.3,nan\n", ["line 2", "must be two finite numbers"]),
        ("angle_deg,radius_m\n0,-0.1\n", ["radius_m must be >= 0"]),
    ],
)
def test_evaluate_bad_targets_file(content, needles, tmp_path, capsys):
    targets = tmp_path / "targets.csv"
    if content is not None:
        targets.write_text(content)
    out = tmp_path / "out" / "eval.json"
    args = ["evaluate", "--checkpoint", PRETRAINED, "--targets-file", targets, "--out", out]
    rc, captured = _call([*args, "--plot", tmp_path / "out" / "p.png"], capsys)
    _assert_one_line_error(rc, captured, *needles, str(targets))
    assert not (tmp_path / "out").exists()


def test_evaluate_unreachable_target(tmp_path, capsys):
    targets = _targets(tmp_path / "t.csv", "x_m,y_m\n0.38,0.07\n2.0,0.0\n")
    out = tmp_path / "out" / "eval.json"
    args = ["evaluate", "--checkpoint", PRETRAINED, "--targets-file", targets, "--out", out]
    rc, captured = _call(args, capsys)
    _assert_one_line_error(rc, captured, "target 1 at [2.0, 0.0] m", "reachable workspace")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda path: path, "no checkpoint at"),
        (lambda path: _corrupt_run(path), "is corrupt or unreadable"),
    ],
    ids=["missing", "corrupt"],
)
def test_evaluate_bad_checkpoint(tmp_path, capsys, make, needle):
    targets = _targets(tmp_path / "t.csv", "x_m,y_m\n0.38,0.07\n")
    out = tmp_path / "out" / "eval.json"
    ckpt = make(tmp_path / "run")
    args = ["evaluate", "--checkpoint", ckpt, "--targets-file", targets, "--out", out]
    rc, captured = _call(args, capsys)
    _assert_one_line_error(rc, captured, needle, str(ckpt))
    assert not (tmp_path / "out").exists()


def _corrupt_run(path):
    path.mkdir()
    (path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    return path


def test_evaluate_needs_its_arguments(tmp_path, capsys):
    rc, captured = _call(["evaluate", "--checkpoint", PRETRAINED], capsys)
    _assert_one_line_error(rc, captured, "required", "--targets-file", "--out")


@pytest.mark.parametrize("atol_mm", [2.5e-4])
def test_evaluate_the_shipped_run_on_its_own_targets(tmp_path, capsys, atol_mm):
    """The shipped run's A-H, given as a targets file, give the errors its metrics.json holds.

    metrics.json comes from training's evaluation through the compiled plant, ``evaluate``
    runs it eagerly: float32 rounding differs, measured up to 1.1e-4 mm (target A).
    """
    metrics = json.loads((PRETRAINED / "metrics.json").read_text())
    rows = "".join(f"{x!r},{y!r}\n" for x, y in metrics["targets_m"])
    targets = _targets(tmp_path / "t.csv", "x_m,y_m\n" + rows)
    out, png = tmp_path / "eval" / "eval.json", tmp_path / "eval" / "reach.png"
    args = ["evaluate", "--checkpoint", PRETRAINED, "--targets-file", targets, "--out", out]
    rc, captured = _call([*args, "--plot", png], capsys)
    assert rc == 0, captured.err
    result = json.loads(out.read_text())
    assert result["final_error_mm"] == pytest.approx(metrics["final_error_mm"], abs=atol_mm)
    assert f"8 targets, mean error {result['mean_error_mm']:.3f} mm" in captured.out
    assert png.stat().st_size > 0


# ---------------------------------------------------------------------------- exec-floor
@pytest.mark.parametrize(
    "args, needles",
    [
        (["--iterations", "0"], ["--iterations", "'0'"]),
        (["--starts", "0"], ["--starts", "'0'"]),
        (["--seed", "x"], ["--seed", "'x'"]),
        (["--init", "paper"], ["--init", "invalid choice: 'paper'"]),
    ],
)
def test_exec_floor_bad_input(args, needles, tmp_path, capsys):
    rc, captured = _call(["exec-floor", *args, "--out", tmp_path / "floor.json"], capsys)
    _assert_one_line_error(rc, captured, *needles)
    assert list(tmp_path.iterdir()) == []


def test_exec_floor_needs_an_out(capsys):
    rc, captured = _call(["exec-floor", "--seed", "0"], capsys)
    _assert_one_line_error(rc, captured, "required", "--out")


@pytest.fixture
def short_floor(monkeypatch):
    """``run_exec_floor`` with 60-step reaches instead of 270 (the CLI has no option for it; a
    270-step floor of 8 targets takes ~20 s here); records the CLI's arguments."""
    from neuromotor.analysis import floor as module

    calls = []
    real = module.run_exec_floor

    def short(seed, out, **kwargs):
        calls.append({"seed": seed, **kwargs})
        return real(seed, out, execution_steps=60, **kwargs)

    monkeypatch.setattr(module, "run_exec_floor", short)
    return calls


def _check_floor_json(data, steps):
    import torch

    from neuromotor.networks import ExecutionInit, ExecutionRNN
    from neuromotor.plant.arm import Arm
    from neuromotor.rollout import Reacher
    from neuromotor.task import CenterOutTask

    arm = Arm()
    task = CenterOutTask(arm.kinematics)
    gen = torch.Generator().manual_seed(data["seed"])
    net = ExecutionRNN(ExecutionInit.default(), generator=gen)
    with torch.no_grad():
        err = Reacher(task, net, arm, steps).final_error_mm(
            torch.tensor(data["x0"]), task.targets()
        )
    # the stored initial states of the seed's execution network reach the stored errors
    assert err.double().tolist() == pytest.approx(data["final_error_mm"], rel=1e-6)


def test_exec_floor_tiny_run(tmp_path, capsys, short_floor):
    out = tmp_path / "floor.json"
    args = ["exec-floor", "--seed", "2", "--iterations", "1", "--starts", "2", "--out", out]
    rc, captured = _call(args, capsys)
    assert rc == 0, captured.err
    assert short_floor == [
        {
            "seed": 2,
            "init_name": "default",
            "iterations": 1,
            "starts": 2,
            "device": torch.device("cpu"),
        }
    ]
    data = json.loads(out.read_text())
    assert data["seed"] == 2 and data["init"] == "default" and data["iterations"] == 1
    assert f"wrote {out}: init=default seed=2 mean floor {data['mean_error_mm']:.4f} mm" in (
        captured.out
    )
    _check_floor_json(data, 60)


@pytest.mark.slow
def test_exec_floor_full_length_run(tmp_path, capsys):
    out = tmp_path / "floor.json"
    rc, captured = _call(["exec-floor", "--seed", "2", "--iterations", "1", "--out", out], capsys)
    assert rc == 0, captured.err
    _check_floor_json(json.loads(out.read_text()), 270)


# ---------------------------------------------------------------------------- fault-tolerance
@pytest.mark.parametrize(
    "args, needles",
    [
        (["--horizon", "0"], ["--horizon must be positive (s), got 0.0"]),
        (["--horizon", "-0.27"], ["--horizon must be positive (s), got -0.27"]),
        (["--horizon", "nan"], ["--horizon", "expected a finite number, got 'nan'"]),
        (["--gramian", "exact"], ["--gramian", "invalid choice: 'exact'"]),
    ],
)
def test_fault_tolerance_bad_input(args, needles, tmp_path, capsys):
    out = tmp_path / "ft"
    rc, captured = _call(
        ["fault-tolerance", "--checkpoint", PRETRAINED, *args, "--out", out], capsys
    )
    _assert_one_line_error(rc, captured, *needles)
    assert list(tmp_path.iterdir()) == []


def test_fault_tolerance_bad_checkpoint(tmp_path, capsys):
    missing = tmp_path / "missing"
    rc, captured = _call(
        ["fault-tolerance", "--checkpoint", missing, "--out", tmp_path / "ft"], capsys
    )
    _assert_one_line_error(rc, captured, "no checkpoint at", str(missing))
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def small_fault_tolerance(monkeypatch):
    """The library call with one target and one norm (the CLI has no option for either: its
    default run is 4 norms x 8 targets x 400 perturbed reaches); records the CLI's arguments."""
    from neuromotor.analysis import fault_tolerance as module

    calls = []
    real = module.fault_tolerance

    def small(checkpoint_dir, out_dir, **kwargs):
        calls.append(kwargs)
        return functools.partial(real, norms=(1.0,), n_targets=1, signs="positive")(
            checkpoint_dir, out_dir, **kwargs
        )

    monkeypatch.setattr(module, "fault_tolerance", small)
    return calls


@pytest.mark.parametrize("gramian, horizon", [("trajectory", "0.1")])
def test_fault_tolerance_tiny_run(tmp_path, capsys, small_fault_tolerance, gramian, horizon):
    out = tmp_path / "ft"
    args = ["fault-tolerance", "--checkpoint", PRETRAINED, "--gramian", gramian, "--out", out]
    args += [] if horizon is None else ["--horizon", horizon]
    rc, captured = _call(args, capsys)
    assert rc == 0, captured.err
    assert small_fault_tolerance == [
        {
            "horizon_s": None if horizon is None else float(horizon),
            "gramian": gramian,
            "device": torch.device("cpu"),
        }
    ]
    result = json.loads((out / "results.json").read_text())
    assert (
        result["gramian"] == gramian
        and result["horizon_s"] == small_fault_tolerance[0]["horizon_s"]
    )
    rho = round(result["spearman"]["1"]["rho"], 3)
    assert f"Spearman rho per noise norm {{'1': {rho}}}" in captured.out
    assert (out / "fig12_fault_tolerance.png").stat().st_size > 0
