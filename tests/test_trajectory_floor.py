"""The floor under trajectory costs: Levenberg-Marquardt with R residuals and the effort term."""

from __future__ import annotations

import pytest
import torch

from neuromotor.analysis.floor import LevenbergMarquardt, optimize_initial_states
from neuromotor.analysis.trajectory_floor import TrajectoryLM, trajectory_floor
from neuromotor.networks import ExecutionRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask
from neuromotor.trajectory import TrajectoryCost

F64 = torch.float64
STEPS = 60  # a short execution keeps the test fast


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


def _reacher(arm, cost=None):
    task = CenterOutTask(arm.kinematics, radius_m=0.03, trajectory=cost)
    return Reacher(task, ExecutionRNN(generator=0, dtype=F64), arm, STEPS)


def test_without_costs_it_is_the_eq32_floor(arm64):
    r = _reacher(arm64)
    targets = r.task.targets(dtype=F64)[:2]
    ours = trajectory_floor(r, targets, TrajectoryLM(iterations=4))
    ref = optimize_initial_states(r, targets, LevenbergMarquardt(iterations=4))
    assert ours["residuals_per_target"] == 4 and ours["trajectory_loss"] is None
    got = torch.tensor([c[1] for c in ours["curve"]])
    want = torch.tensor([c[0] for c in ref.curve])
    assert torch.allclose(got, want, rtol=1e-6)
    assert torch.allclose(torch.tensor(ours["x0"], dtype=F64), ref.x_e0, atol=1e-8)


def test_with_costs_the_loss_falls_and_is_the_tasks(arm64):
    cost = TrajectoryCost(tracking=1.0, duration_s=0.04, onset_s=0.01, effort_m2=1e-5)
    r = _reacher(arm64, cost)
    targets = r.task.targets(dtype=F64)[:2]
    res = trajectory_floor(r, targets, TrajectoryLM(iterations=5))
    loss = [c[2] for c in res["curve"]]
    assert all(b <= a for a, b in zip(loss, loss[1:], strict=False))  # best so far
    assert loss[-1] < 0.5 * loss[0]
    # residuals: 4 of eq. (32) and 2 per hand sample after the start (every 10 steps)
    assert res["residuals_per_target"] == 4 + 2 * (STEPS // 10)
    x0 = torch.tensor(res["x0"], dtype=F64)
    with torch.no_grad():
        o = r.outcome(x0, targets)
    assert torch.allclose(o.loss, torch.tensor(res["loss"], dtype=F64), rtol=1e-10)
    assert res["curve"][-1][2] == pytest.approx(float(o.loss.mean()), rel=1e-8)
    assert set(res["measures"]) >= {"linearity", "speed_profile_r2", "speed_peaks"}


def test_bad_arguments(arm64):
    r = _reacher(arm64)
    targets = r.task.targets(dtype=F64)[:2]
    with pytest.raises(ValueError, match="optimizer must be a TrajectoryLM"):
        trajectory_floor(r, targets, LevenbergMarquardt())
    with pytest.raises(ValueError, match="initial_states must have shape"):
        trajectory_floor(r, targets, initial_states=torch.zeros(3, 200, dtype=F64))
    with pytest.raises(ValueError, match="iterations must be"):
        TrajectoryLM(iterations=0)
