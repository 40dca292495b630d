"""Trajectory costs: the minimum-jerk reference, the terms against analytic values, the sampled
rollout, the reacher's scoring and the configuration."""

from __future__ import annotations

import json
import math

import pytest
import torch

from neuromotor.cli import main
from neuromotor.config import override
from neuromotor.networks import ExecutionRNN
from neuromotor.plant.arm import Arm
from neuromotor.plant.sampled import rollout_sampled, sample_steps
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask
from neuromotor.training import TrainingConfig
from neuromotor.trajectory import (
    TrajectoryCost,
    minimum_jerk_reference,
    minimum_jerk_reference_velocity,
)

F64 = torch.float64


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


def test_reference_is_a_straight_minimum_jerk_reach():
    start = torch.tensor([0.0, 0.0], dtype=F64)
    targets = torch.tensor([[0.14, 0.0], [0.0, -0.1]], dtype=F64)
    t = torch.tensor([0.0, 0.02, 0.12, 0.22, 0.27], dtype=F64)
    ref = minimum_jerk_reference(t, start, targets, duration_s=0.2, onset_s=0.02)
    assert torch.equal(ref[0], start.expand(2, 2)) and torch.equal(ref[1], start.expand(2, 2))
    assert torch.allclose(ref[2], targets / 2)  # half-way at half the duration
    assert torch.equal(ref[3], targets) and torch.equal(ref[4], targets)  # at rest after
    # on the line: the cross product with the direction is zero
    cross = ref[..., 0] * targets[:, 1] - ref[..., 1] * targets[:, 0]
    assert float(cross.abs().max()) < 1e-15


def test_tracking_residuals_are_the_mean_squared_deviation():
    cost = TrajectoryCost(tracking=2.0, duration_s=0.1, onset_s=0.0)
    t = torch.arange(6, dtype=F64) * 0.02
    start = torch.zeros(2, dtype=F64)
    targets = torch.tensor([[0.1, 0.0]], dtype=F64)
    ref = minimum_jerk_reference(t, start, targets, 0.1)
    offset = torch.tensor([0.0, 0.003], dtype=F64)  # 3 mm beside the reference all the way
    pos = ref + offset
    pos[0] = start  # sample 0 is the start and is not scored
    r = cost.residuals(t, pos, torch.zeros_like(pos), start, targets)
    assert r.shape == (1, 10)
    assert float((r**2).sum()) == pytest.approx(2.0 * 0.003**2)


def test_velocity_residuals_against_the_reference_velocity():
    cost = TrajectoryCost(tracking=0.0, tracking_velocity_s2=0.005, duration_s=0.1, onset_s=0.01)
    t = torch.arange(13, dtype=F64) * 0.01
    start = torch.zeros(2, dtype=F64)
    targets = torch.tensor([[0.1, 0.05]], dtype=F64)
    v_ref = minimum_jerk_reference_velocity(t, start, targets, 0.1, 0.01)
    assert torch.equal(v_ref[:2], torch.zeros_like(v_ref[:2]))  # at rest before the onset
    assert torch.equal(v_ref[-1], torch.zeros_like(v_ref[-1]))  # and after the end
    # the derivative of the reference position
    fine = torch.linspace(0.0, 0.12, 12001, dtype=F64)
    p = minimum_jerk_reference(fine, start, targets, 0.1, 0.01)
    dp = torch.gradient(p[:, 0, 0], spacing=(fine,))[0]
    v_fine = minimum_jerk_reference_velocity(fine, start, targets, 0.1, 0.01)[:, 0, 0]
    assert torch.allclose(dp[1:-1], v_fine[1:-1], atol=1e-5)
    pos = minimum_jerk_reference(t, start, targets, 0.1, 0.01)
    r = cost.residuals(t, pos, v_ref, start, targets)
    assert r.shape == (1, 24) and float(r.abs().max()) < 1e-15
    r = cost.residuals(t, pos, v_ref + torch.tensor([0.02, 0.0], dtype=F64), start, targets)
    assert float((r**2).sum()) == pytest.approx(0.005 * 0.02**2)


def test_jerk_residuals_are_exact_for_a_cubic_path():
    # p(t) = c t^3: jerk 6 c everywhere; the velocity 3 c t^2 has an exact second difference
    c = torch.tensor([2.0, -1.0], dtype=F64)
    t = torch.arange(11, dtype=F64) * 0.01
    vel = 3 * c * t[:, None, None] ** 2
    pos = c * t[:, None, None] ** 3
    cost = TrajectoryCost(tracking=0.0, jerk_s6=1e-6)
    r = cost.residuals(t, pos, vel, torch.zeros(2, dtype=F64), pos[-1])
    assert r.shape == (1, 2 * 9)
    assert float((r**2).sum()) == pytest.approx(1e-6 * float((6 * c).pow(2).sum()), rel=1e-9)


def test_effort_is_the_mean_summed_squared_excitation():
    z = torch.full((10, 3, 9), 0.5, dtype=F64)
    z[:, 1] = 0.0
    e = TrajectoryCost(tracking=0.0, effort_m2=1e-4).effort(z)
    assert torch.allclose(e, torch.tensor([1e-4 * 9 * 0.25, 0.0, 1e-4 * 9 * 0.25], dtype=F64))
    assert torch.equal(TrajectoryCost().effort(z), torch.zeros(3, dtype=F64))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"tracking": 0.0}, "needs a positive weight"),
        ({"tracking": -1.0}, "tracking must be"),
        ({"duration_s": 0.0}, "duration_s must be positive"),
        ({"onset_s": math.inf}, "onset_s must be"),
        ({"sample_every_steps": 0}, "sample_every_steps"),
        ({"jerk_s6": math.nan}, "jerk_s6"),
    ],
)
def test_bad_costs_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrajectoryCost(**kwargs)


def test_reference_must_end_within_the_execution(arm64):
    task = CenterOutTask(arm64.kinematics, trajectory=TrajectoryCost(duration_s=0.3))
    with pytest.raises(ValueError, match="must end within the execution"):
        Reacher(task, ExecutionRNN(generator=0, dtype=F64), arm64)


@pytest.mark.parametrize("every", [1, 7, 10, 270])
def test_sampled_rollout_equals_the_recorded_one(arm64, every):
    gen = torch.Generator().manual_seed(3)
    q0 = torch.tensor([[0.9, 1.5], [0.7, 1.2]], dtype=F64)
    s0 = arm64.rest_state(q0, 0.01)
    u = torch.rand(40, 2, 9, generator=gen, dtype=F64)
    s = rollout_sampled(arm64, s0, u, every)
    full = arm64.rollout(s0, u, record=True)
    steps = sample_steps(40, every)
    assert s.steps.tolist() == steps and steps[-1] == 40
    assert torch.equal(s.q, full.q[steps]) and torch.equal(s.qd, full.qd[steps])
    final = arm64.rollout(s0, u, record=False)
    assert torch.equal(s.final_state.q, final.q) and torch.equal(s.final_state.qd, final.qd)


def test_sample_steps():
    assert sample_steps(270, 10) == list(range(0, 271, 10))
    assert sample_steps(25, 10) == [0, 10, 20, 25]
    with pytest.raises(ValueError, match="every must be a positive integer"):
        sample_steps(10, 0)


def _reachers(arm, cost, steps=60):
    net = ExecutionRNN(generator=5, dtype=F64)
    plain = Reacher(CenterOutTask(arm.kinematics), net, arm, steps)
    costly = Reacher(CenterOutTask(arm.kinematics, trajectory=cost), net, arm, steps)
    return plain, costly


def test_outcome_adds_the_trajectory_terms_to_eq32(arm64):
    cost = TrajectoryCost(
        tracking=1.5, duration_s=0.04, onset_s=0.01, effort_m2=1e-4, jerk_s6=1e-12
    )
    plain, costly = _reachers(arm64, cost)
    gen = torch.Generator().manual_seed(0)
    x0 = 0.3 * torch.randn(3, 200, generator=gen, dtype=F64)
    targets = plain.task.targets(dtype=F64)[:3]
    with torch.no_grad():
        a, b = plain.outcome(x0, targets), costly.outcome(x0, targets)
        reach = costly.reach(x0)
    assert a.trajectory_loss is None
    assert torch.allclose(a.hand_pos, b.hand_pos, atol=1e-12, rtol=0)
    assert torch.allclose(a.loss + b.trajectory_loss, b.loss, rtol=1e-12, atol=0)
    # the same terms from the recorded reach, through the task
    tr = reach.trajectory
    k = sample_steps(60, 10)
    expected = costly.task.trajectory_loss(
        tr.time_s[k], tr.hand_position_m[k], tr.hand_velocity_mps[k], reach.z, targets
    )
    assert torch.allclose(b.trajectory_loss, expected, rtol=1e-9, atol=0)
    assert bool((b.trajectory_loss > 0).all())


def test_trajectory_loss_has_the_gradient_of_finite_differences(arm64):
    cost = TrajectoryCost(tracking=1.0, duration_s=0.03, onset_s=0.0, effort_m2=1e-3)
    _, costly = _reachers(arm64, cost, steps=30)
    gen = torch.Generator().manual_seed(1)
    x0 = (0.3 * torch.randn(1, 200, generator=gen, dtype=F64)).requires_grad_(True)
    target = costly.task.targets(dtype=F64)[:1]
    (g,) = torch.autograd.grad(costly.outcome(x0, target).loss.sum(), x0)
    d = torch.randn(1, 200, generator=gen, dtype=F64)
    eps = 1e-6
    with torch.no_grad():
        up = costly.outcome(x0 + eps * d, target).loss
        down = costly.outcome(x0 - eps * d, target).loss
    fd, ad = float((up - down) / (2 * eps)), float((g * d).sum())
    assert fd == pytest.approx(ad, rel=5e-8)  # measured 9.4e-9


def test_default_task_is_eq32_alone(arm64):
    plain, _ = _reachers(arm64, TrajectoryCost(duration_s=0.04))
    assert plain.task.trajectory is None
    x0 = torch.zeros(2, 200, dtype=F64)
    targets = plain.task.targets(dtype=F64)[:2]
    with torch.no_grad():
        o = plain.outcome(x0, targets)
        p, v = plain.final_hand(x0)
    assert torch.equal(o.loss, plain.task.loss(p, v, targets))
    with pytest.raises(ValueError, match="needs a task with trajectory costs"):
        plain.trajectory_terms(x0, targets)


def test_trajectory_cost_is_configuration():
    c = override(TrainingConfig(), ["task.trajectory=TrajectoryCost", "task.trajectory.tracking=2"])
    assert c.task.trajectory == TrajectoryCost(tracking=2.0)
    again = TrainingConfig.from_dict(json.loads(json.dumps(c.to_dict())))
    assert again == c and again.task.trajectory.tracking == 2.0
    c = override(TrainingConfig(), ['task.trajectory={"tracking": 0.5, "effort_m2": 1e-5}'])
    assert c.task.trajectory == TrajectoryCost(tracking=0.5, effort_m2=1e-5)
    assert TrainingConfig().task.trajectory is None  # the paper's eq. (32) by default
    assert TrainingConfig().task.to_dict()["trajectory"] is None
    with pytest.raises(ValueError, match="task.trajectory: .*needs a positive weight"):
        override(TrainingConfig(), ['task.trajectory={"tracking": 0}'])


def test_cli_task_preset(capsys):
    assert main(["train", "--task", "human-like", "--show-config"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert TrainingConfig.from_dict(shown).task.trajectory == TrajectoryCost()
    assert main(["train", "--show-config"]) == 0
    assert json.loads(capsys.readouterr().out)["task"]["trajectory"] is None
    args = ["train", "--task", "human-like", "--set", "task.trajectory.duration_s=0.18"]
    assert main([*args, "--show-config"]) == 0
    assert json.loads(capsys.readouterr().out)["task"]["trajectory"]["duration_s"] == 0.18
    assert main(["train", "--task", "robot", "--show-config"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_node_perturbation_follows_the_loss_equivalent_error(arm64):
    from neuromotor.learning.node_perturbation import NodePerturbation, NodePerturbationConfig
    from neuromotor.networks import PreparationRNN

    plain, costly = _reachers(arm64, TrajectoryCost(duration_s=0.04, onset_s=0.0), steps=50)
    cfg = NodePerturbationConfig(noise_draws=2, sigma_reference_mm=10.0)
    for reacher, with_costs in ((plain, False), (costly, True)):
        prep = PreparationRNN(generator=3, dtype=F64)
        targets = reacher.task.targets(dtype=F64)[:2]
        learner = NodePerturbation(cfg, prep, reacher, targets, torch.Generator().manual_seed(0))
        info = learner.step(0.0)
        endpoint = info["noise_free_error_mm"]
        if with_costs:  # sqrt(L / gamma1) in mm, trajectory terms included
            want = torch.sqrt(info["noise_free_loss"]) / 1e-3
            assert bool((want > endpoint).all())
        else:
            want = endpoint
        assert torch.allclose(learner.last_error_mm, want, rtol=1e-12)
