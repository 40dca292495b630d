"""``--device`` on every command that runs rollouts, and the checks of a device name.

No GPU here: the CUDA paths are tested as far as a CPU allows, by the error a missing device
gives, by a mocked ``torch.cuda`` that claims GPUs (the device then reaches the library function
that runs the rollouts), and by the CPU device given explicitly.
"""

from __future__ import annotations

import pytest
import torch

from neuromotor.cli import main
from neuromotor.devices import available_devices, resolve_device


def _fake_gpus(monkeypatch, n: int) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: n > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: n)


def test_cpu_and_none_resolve_to_the_cpu():
    assert resolve_device(None) == torch.device("cpu")
    assert resolve_device(" cpu ") == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")
    assert available_devices()[0] == "cpu"


@pytest.mark.parametrize(
    "device, match",
    [
        ("gpu", "must be a torch device such as cpu, cuda or cuda:1, got 'gpu'"),
        ("cuda:x", "got 'cuda:x'"),
        ("meta", "not on 'meta'"),
        (3, "device name or torch.device"),
    ],
)
def test_bad_device_names_are_refused(device, match):
    with pytest.raises(ValueError, match=match):
        resolve_device(device)


def test_a_missing_gpu_is_refused_with_what_is_here(monkeypatch):
    _fake_gpus(monkeypatch, 0)
    with pytest.raises(ValueError, match=r"--device 'cuda': no cuda device .*available here: cpu"):
        resolve_device("cuda", name="--device")


def test_gpu_indices_are_checked_against_the_count(monkeypatch):
    _fake_gpus(monkeypatch, 2)
    assert resolve_device("cuda") == torch.device("cuda")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    assert "cuda:1" in available_devices()
    with pytest.raises(ValueError, match=r"has 2 cuda device\(s\) \(indices 0-1\)"):
        resolve_device("cuda:2")


# every command that runs rollouts, with the library function its --device reaches
COMMANDS = {
    "train": (["train", "--episodes", "24"], "neuromotor.training", "train"),
    "evaluate": (
        ["evaluate", "--checkpoint", "c", "--targets-file", "t.csv"],
        "neuromotor.analysis.evaluation",
        "evaluate",
    ),
    "generalize": (
        ["generalize", "--checkpoint", "c", "--targets-file", "t.csv"],
        "neuromotor.generalization.experiment",
        "generalize",
    ),
    "fault-tolerance": (
        ["fault-tolerance", "--checkpoint", "c"],
        "neuromotor.analysis.fault_tolerance",
        "fault_tolerance",
    ),
    "exec-floor": (["exec-floor"], "neuromotor.analysis.floor", "run_exec_floor"),
    "reproduce": (["reproduce", "--quick"], "neuromotor.reproduce", "reproduce"),
    "sweep": (["sweep", "--executor", "local"], "neuromotor.sweep", "sweep"),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_refuses_a_missing_gpu_before_any_work(command, tmp_path, capsys):
    args, module, func = COMMANDS[command]
    out = tmp_path / "out"
    rc = main([*args, "--out", str(out), "--device", "cuda"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "--device 'cuda': no cuda device is available" in err
    assert not out.exists()


class _Called(Exception):
    pass


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("device", ["cuda", "cuda:1", "cpu"])
def test_every_command_passes_its_device_on(command, device, tmp_path, capsys, monkeypatch):
    """With (mocked) GPUs the device reaches the function that runs the rollouts."""
    import importlib

    args, module, func = COMMANDS[command]
    _fake_gpus(monkeypatch, 2)
    seen = {}

    def fake(*a, **kw):
        seen["device"] = kw.get("device")
        raise _Called

    monkeypatch.setattr(importlib.import_module(module), func, fake)
    with pytest.raises(_Called):
        main([*args, "--out", str(tmp_path / "out"), "--device", device])
    assert torch.device(seen["device"]) == torch.device(device)


def test_train_on_an_explicit_cpu_device(tmp_path, capsys):
    args = ["train", "--episodes", "24", "--set", "learner.noise_draws=2", "--set",
            "eval_every=24", "--set", "compile_plant=false", "--set", "floor_iterations=0",
            "--no-progress", "--device", "cpu", "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    assert "device=cpu" in capsys.readouterr().out
    assert (tmp_path / "metrics.json").is_file()


def test_exec_floor_runs_on_the_device_it_is_given(tmp_path):
    from neuromotor.analysis.floor import LevenbergMarquardt, exec_floor

    r = exec_floor(0, optimizer=LevenbergMarquardt(iterations=1), execution_steps=20,
                   device="cpu")  # fmt: skip
    assert r["device"] == "cpu" and len(r["final_error_mm"]) == 8
