"""Tests of the execution-network floor: the optimizer lowers eq. (32), reports re-evaluate."""

from __future__ import annotations

import copy
import json
import math

import pytest
import torch

from neuromotor.analysis.floor import (
    Adam,
    LevenbergMarquardt,
    exec_floor,
    execution_init,
    optimize_initial_states,
    resting_state,
    run_exec_floor,
)
from neuromotor.networks import ExecutionInit, ExecutionRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask
from neuromotor.units import MM

STEPS = 60  # short reaches keep these tests fast; the floor itself uses 270


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm()


@pytest.fixture(scope="module")
def task(arm) -> CenterOutTask:
    return CenterOutTask(arm.kinematics)


@pytest.fixture(scope="module")
def reacher(task, arm) -> Reacher:
    return Reacher(task, ExecutionRNN(ExecutionInit.default(), generator=0), arm, STEPS)


def _near_targets(task: CenterOutTask, radius_m: float = 0.01) -> torch.Tensor:
    """Two targets at ``radius_m`` from p_S (reachable in a short reach)."""
    angles = torch.tensor([0.0, 0.5 * math.pi], dtype=torch.float64)
    return task.circle(angles, radius_m).float()


@pytest.mark.parametrize("init_name", ["default", "table2"])
def test_resting_state_is_the_fixed_point(init_name):
    net = ExecutionRNN(execution_init(init_name), generator=3, dtype=torch.float64)
    x = resting_state(net)
    residual = net.J_e @ torch.tanh(x) + net.b_e - x  # eq. (9) at rest
    assert float(residual.abs().max()) < 1e-10
    x_e, _ = net.execute(x[None], steps=20)
    assert torch.allclose(x_e[-1, 0], x, atol=1e-10, rtol=0)


@pytest.mark.parametrize("level, tol", [(0.2, 1e-12), (0.35, 1e-12)])
def test_rest_excitation_reads_out_at_rest(level, tol):
    init = ExecutionInit(
        spectral_radius=0.99, V_e_bound=0.2, self_coupling=0.8, rest_excitation=level
    )
    net = ExecutionRNN(init, generator=5, dtype=torch.float64)
    z = net.readout(resting_state(net)[None])
    assert torch.allclose(z, torch.full_like(z, level), atol=tol, rtol=0)


@pytest.mark.parametrize(
    "optimizer, factor",
    [(LevenbergMarquardt(iterations=3), 0.05), (Adam(iterations=4, lr=0.02), 0.3)],
)
def test_optimizer_lowers_the_loss_and_reports_a_reevaluation(reacher, task, optimizer, factor):
    targets = _near_targets(task)
    x_rest = resting_state(reacher.exec_net).expand(2, -1)
    with torch.no_grad():
        loss_rest = reacher.loss_from_initial_states(x_rest, targets)
    res = optimize_initial_states(reacher, targets, optimizer)
    assert (res.loss < factor * loss_rest).all()
    assert len(res.curve) == optimizer.iterations
    # the reported numbers are a noise-free rollout of the returned initial states
    with torch.no_grad():
        loss, err = reacher.score(res.x_e0, targets)
        speed = reacher.final_hand(res.x_e0)[1].norm(dim=-1)
    assert torch.equal(res.final_error_mm, err)
    assert torch.equal(res.loss, loss)
    assert torch.equal(res.final_speed_mps, speed)
    # the sensitivities are the norms of d p_final / d x_e(0) at the returned states: here
    # the Jacobian comes from autograd of each target's own reach (float64)
    arm64 = Arm().double()
    r64 = Reacher(
        CenterOutTask(arm64.kinematics), copy.deepcopy(reacher.exec_net).double(), arm64, STEPS
    )
    for k in range(2):
        x = res.x_e0[k : k + 1].double()
        J = torch.autograd.functional.jacobian(lambda x: r64.final_hand(x)[0][0], x)[:, 0] / MM
        torch.testing.assert_close(
            res.sensitivity_mm[k].double(), torch.linalg.matrix_norm(J, ord=2), rtol=1e-3, atol=0
        )
        torch.testing.assert_close(
            res.sensitivity_frobenius_mm[k].double(), torch.linalg.norm(J), rtol=1e-3, atol=0
        )


def test_sensitivity_predicts_a_small_perturbation(reacher, task):
    targets = _near_targets(task)
    res = optimize_initial_states(reacher, targets, LevenbergMarquardt(iterations=1))
    gen = torch.Generator().manual_seed(0)
    eps = 1e-3
    with torch.no_grad():
        p0 = reacher.final_hand(res.x_e0)[0]
        shifts = []
        for _ in range(16):
            dx = eps * torch.randn(res.x_e0.shape, generator=gen)
            shifts.append((reacher.final_hand(res.x_e0 + dx)[0] - p0).norm(dim=-1) * 1e3)
    rms = torch.stack(shifts).pow(2).mean(0).sqrt()
    predicted = eps * res.sensitivity_frobenius_mm
    assert torch.allclose(rms, predicted, rtol=0.35, atol=0)


def test_deterministic_for_a_fixed_seed(reacher, task):
    targets = _near_targets(task)
    runs = [
        optimize_initial_states(
            reacher,
            targets,
            LevenbergMarquardt(iterations=2),
            starts=2,
            generator=torch.Generator().manual_seed(7),
        )
        for _ in range(2)
    ]
    assert torch.equal(runs[0].x_e0, runs[1].x_e0)
    assert torch.equal(runs[0].final_error_mm, runs[1].final_error_mm)
    other = optimize_initial_states(
        reacher,
        targets,
        LevenbergMarquardt(iterations=2),
        starts=2,
        generator=torch.Generator().manual_seed(8),
    )
    assert not torch.equal(runs[0].x_e0, other.x_e0)  # the seed is used


def test_exec_floor_json_reevaluates(tmp_path, arm, task):
    out = tmp_path / "floor.json"
    result = run_exec_floor(3, out, "default", iterations=1, execution_steps=STEPS)
    data = json.loads(out.read_text())
    assert data["seed"] == 3 and data["init"] == "default" and data["iterations"] == 1
    assert len(data["final_error_mm"]) == 8 and len(data["x0"]) == 8
    assert data["mean_error_mm"] == pytest.approx(sum(data["final_error_mm"]) / 8, rel=1e-12)
    assert data["final_error_mm"] == result["final_error_mm"]
    for key in ("loss", "mean_loss", "wall_time_s", "curve", "x0_norm", "sensitivity_mm"):
        assert key in data
    # the same network from the seed, the stored x0: the same errors
    net = ExecutionRNN(ExecutionInit.default(), generator=torch.Generator().manual_seed(3))
    r = Reacher(task, net, arm, STEPS)
    x0 = torch.tensor(data["x0"], dtype=torch.float32)
    with torch.no_grad():
        err = r.final_error_mm(x0, task.targets())
    assert err.double().tolist() == data["final_error_mm"]


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: execution_init("tabel2"), "tabel2"),
        (lambda: exec_floor(0, "paper"), "paper"),
        (lambda: run_exec_floor(0, "unused.json", "nope"), "nope"),
        (lambda: exec_floor(0, 1.5), "init"),
        (lambda: exec_floor("0"), "seed"),
        (lambda: exec_floor(0, dtype=torch.float16), "dtype"),
        (lambda: LevenbergMarquardt(iterations=0), "iterations"),
        (lambda: LevenbergMarquardt(increase=1.0), "increase"),
        (lambda: Adam(lr=0.01, lr_final=0.1), "lr_final"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"starts": 0}, "starts"),
        ({"starts": 2}, "generator"),
        ({"l2_penalty_mm2": -1.0}, "l2_penalty_mm2"),
        ({"start_std": float("nan")}, "start_std"),
        ({"optimizer": "adam"}, "optimizer"),
    ],
)
def test_bad_optimizer_arguments_raise(reacher, task, kwargs, match):
    with pytest.raises(ValueError, match=match):
        optimize_initial_states(reacher, _near_targets(task), **kwargs)


def test_unreachable_target_raises(reacher, task):
    far = task.start_hand().float()[None] + torch.tensor([[0.0, 1.0]])
    with pytest.raises(ValueError, match="outside the reachable workspace"):
        optimize_initial_states(reacher, far)


@pytest.mark.slow
@pytest.mark.parametrize("seed, bound_mm", [(0, 0.3), (1, 0.3), (2, 0.3)])
def test_default_floor_is_below_bound(seed, bound_mm):
    result = exec_floor(seed, "default")
    assert result["mean_error_mm"] < bound_mm
