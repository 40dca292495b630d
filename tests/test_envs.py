"""The batched env: its physics against the plant, its senses, forces, tasks, errors, gradients."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
import torch

from neuromotor.envs import (
    ArmEnv,
    CurlFieldReach,
    DelayedCenterOut,
    DelayLine,
    GRUPolicy,
    JointProprioception,
    MuscleProprioception,
    ObservationModel,
    PaperCenterOut,
    PostureHold,
    RandomTargetReach,
    ReachCost,
    StepLoad,
    ViscousField,
    curl_schedule,
    forced_step,
    joint_torque_of_hand_force,
)
from neuromotor.envs.controllers import PolicyTrainingConfig, rollout_policy, train_policy
from neuromotor.envs.dynamics import ForcedStepper, hand_batch_last
from neuromotor.envs.tasks import NEVER
from neuromotor.plant import Arm, CompliantTendon, RigidTendon
from neuromotor.task import CenterOutTask

F64 = torch.float64
QUIET = ObservationModel(proprioception_noise=0.0, vision_noise_m=0.0)


def _states(arm, batch, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = torch.tensor([0.4, 0.5], dtype=F64) + torch.rand(batch, 2, generator=g, dtype=F64)
    qd = torch.randn(batch, 2, generator=g, dtype=F64)
    a = 0.01 + 0.5 * torch.rand(batch, 9, generator=g, dtype=F64)
    s = arm.rest_state(q, a, qd=qd)
    u = torch.rand(batch, 9, generator=g, dtype=F64)
    return s, u


# ------------------------------------------------------------------ physics
@pytest.mark.parametrize("tendon", [RigidTendon, CompliantTendon])
@pytest.mark.parametrize("batch_last", [False, True])
def test_forced_step_without_load_is_the_arms_step(tendon, batch_last):
    arm = Arm(tendon=tendon()).to(F64)
    s, u = _states(arm, 5)
    want = arm.step(s, u)
    zero = torch.zeros(5, 2, dtype=F64)
    if batch_last:
        t = [None if x is None else x.T.contiguous() for x in (s.q, s.qd, s.activation)]
        lm = None if s.fiber_length is None else s.fiber_length.T.contiguous()
        got = forced_step(arm, type(s)(*t, lm), u.T.contiguous(), zero.T.contiguous(), True)
        got = type(s)(*(None if x is None else x.T for x in (got.q, got.qd, got.activation,
                                                             got.fiber_length)))  # fmt: skip
    else:
        got = forced_step(arm, s, u, zero)
    for w, g in zip(
        (want.q, want.qd, want.activation), (got.q, got.qd, got.activation), strict=True
    ):
        torch.testing.assert_close(g, w, rtol=1e-12, atol=1e-12)


def test_external_torque_enters_as_an_acceleration_through_the_mass_matrix():
    """qdd(tau_ext) - qdd(0) = M(q)^-1 tau_ext (eq. 6 is linear in the torque)."""
    arm = Arm().to(F64)
    s, u = _states(arm, 4, seed=1)
    tau = torch.tensor([[1.0, -0.5]], dtype=F64).expand(4, 2)
    h = arm.dt
    d0 = (forced_step(arm, s, u, torch.zeros_like(tau)).qd - s.qd) / h
    d1 = (forced_step(arm, s, u, tau).qd - s.qd) / h
    M = arm.skeleton.mass_matrix(s.q)
    torch.testing.assert_close(d1 - d0, torch.linalg.solve(M, tau), rtol=1e-9, atol=1e-9)


def test_hand_force_torque_does_the_same_work():
    """tau = J^T F: the joint power tau . qd equals the hand power F . v."""
    arm = Arm().to(F64)
    s, _ = _states(arm, 6, seed=2)
    p, J = arm.kinematics.position_and_jacobian(s.q)
    v = (J @ s.qd.unsqueeze(-1)).squeeze(-1)
    F = torch.randn(6, 2, dtype=F64, generator=torch.Generator().manual_seed(3))
    tau = joint_torque_of_hand_force(J, F)
    torch.testing.assert_close((tau * s.qd).sum(-1), (F * v).sum(-1), rtol=1e-12, atol=1e-12)


def test_batch_last_hand_and_senses_equal_batch_first():
    arm = Arm().to(F64)
    s, _ = _states(arm, 7, seed=4)
    p, J = arm.kinematics.position_and_jacobian(s.q)
    pb, J1, J2 = hand_batch_last(arm.kinematics, s.q.T.contiguous())
    torch.testing.assert_close(pb.T, p, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(torch.stack([J1.T, J2.T], -1), J, rtol=1e-12, atol=1e-12)
    for sense in (MuscleProprioception(), JointProprioception()):
        a = sense.sense(arm, s.q, s.qd)
        b = sense.sense(arm, s.q.T.contiguous(), s.qd.T.contiguous(), batch_last=True)
        assert a.shape == (7, sense.size)
        torch.testing.assert_close(b.T, a, rtol=1e-12, atol=1e-12)


def test_muscle_proprioception_velocity_is_the_rate_of_its_length():
    arm = Arm().to(F64)
    s, _ = _states(arm, 3, seed=5)
    sense = MuscleProprioception()
    h = 1e-6
    length = lambda q: sense.sense(arm, q, s.qd)[:, :9]  # noqa: E731
    rate = (length(s.q + h * s.qd) - length(s.q - h * s.qd)) / (2 * h)
    k = arm.muscles.constants(s.q)
    vel = sense.sense(arm, s.q, s.qd)[:, 9:] * k.max_fiber_velocity_mps / k.optimal_fiber_length_m
    torch.testing.assert_close(vel, rate, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("batch", [3, 20])
def test_stepper_batch_last_equals_batch_first(batch):
    arm = Arm().to(F64)
    s, u = _states(arm, batch, seed=6)
    p, J = arm.kinematics.position_and_jacobian(s.q)
    v = (J @ s.qd.unsqueeze(-1)).squeeze(-1)
    B = torch.tensor([[0.0, 15.0], [-15.0, 0.0]], dtype=F64)
    ones = torch.ones(batch, 2, dtype=F64)
    w = torch.tensor([1.0, 0.1, 0.01], dtype=F64)
    args = (s, u, v, J, B, ones[:, :1], ones, ones, 0.5 * ones, w)
    sense = MuscleProprioception().sense
    first_stepper = ForcedStepper(arm, 3, sense, layout="batch-first")
    last_stepper = ForcedStepper(arm, 3, sense, layout="batch-last")
    first = first_stepper(*args, first_stepper.geometry(s.q))
    last = last_stepper(*args, last_stepper.geometry(s.q))
    torch.testing.assert_close(last[0].q, first[0].q, rtol=1e-10, atol=1e-12)
    for a, b in zip(first[1:-1], last[1:-1], strict=True):
        torch.testing.assert_close(b, a, rtol=1e-10, atol=1e-10)
    for a, b in zip(first[-1], last[-1], strict=True):  # the geometry at the end, transposed
        torch.testing.assert_close(b.T, a, rtol=1e-10, atol=1e-10)


# ------------------------------------------------------------------ forces
def test_curl_field_is_perpendicular_to_the_velocity_and_does_no_work():
    v = torch.randn(100, 2, dtype=F64, generator=torch.Generator().manual_seed(0))
    for cw in (True, False):
        f = ViscousField.curl(12.0, clockwise=cw)
        F = f.force(v)
        torch.testing.assert_close((F * v).sum(-1), torch.zeros(100, dtype=F64), atol=1e-12, rtol=0)
        torch.testing.assert_close(F.norm(dim=-1), 12.0 * v.norm(dim=-1))
        # clockwise: F is v turned by -90 deg (cross product v x F < 0)
        cross = v[:, 0] * F[:, 1] - v[:, 1] * F[:, 0]
        assert bool((cross < 0).all()) == cw


def test_viscous_field_is_the_matrix_times_the_velocity():
    B = ((-10.0, -11.0), (-11.0, 11.0))
    v = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.3, -0.2]], dtype=F64)
    want = v @ torch.tensor(B, dtype=F64).T
    torch.testing.assert_close(ViscousField(B).force(v), want)


@pytest.mark.parametrize("B", [((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), (1.0, 2.0), [[1.0]], "curl"])
def test_field_of_the_wrong_shape_is_refused(B):
    with pytest.raises(ValueError, match="2x2 matrix"):
        ViscousField(B)


def test_step_load_is_checked():
    with pytest.raises(ValueError, match="hand_force_N"):
        StepLoad(hand_force_N=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="duration_s"):
        StepLoad(duration_s=0.0)
    load = StepLoad(onset_s=0.1, duration_s=0.2)
    assert [load.active(t) for t in (0.05, 0.1, 0.25, 0.35)] == [False, True, True, False]


# ------------------------------------------------------------------ delays
def test_delay_line_returns_the_value_d_pushes_earlier():
    line = DelayLine(3)
    line.fill(torch.tensor(-1.0))
    out = [float(line.push(torch.tensor(float(k)))) for k in range(1, 8)]
    assert out == [-1.0, -1.0, -1.0, 1.0, 2.0, 3.0, 4.0]


def test_delayed_observations_are_the_undelayed_ones_d_steps_earlier():
    obs_model = ObservationModel(
        proprioception=JointProprioception(),
        proprioception_delay_s=0.02,
        vision_delay_s=0.05,
        proprioception_noise=0.0,
        vision_noise_m=0.0,
    )
    env = ArmEnv(RandomTargetReach(duration_s=0.15), observation=obs_model, dt=0.01, dtype=F64)
    obs, info = env.reset(seed=0, options={"batch_size": 3})
    hands, props = [info["hand"]], [torch.cat([env.state.q, env.state.qd], -1)]
    seen = [obs]
    u = torch.full((3, 9), 0.3, dtype=F64)
    for _ in range(env.n_steps):
        obs, *_, step_info = env.step(u)
        hands.append(step_info["hand"])
        props.append(torch.cat([env.state.q, env.state.qd], -1))
        seen.append(obs)
    n_in = env.task.n_inputs
    for k, o in enumerate(seen):
        torch.testing.assert_close(o[:, n_in : n_in + 2], hands[max(k - 5, 0)], rtol=0, atol=0)
        torch.testing.assert_close(o[:, n_in + 2 :], props[max(k - 2, 0)], rtol=0, atol=0)
    assert not torch.equal(hands[-1], hands[0])  # the arm moved: the test can tell


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("proprioception_delay_s", 0.005, "shorter than the control step"),
        ("vision_delay_s", 0.001, "shorter than the control step"),
        ("vision_delay_s", 0.075, "not a whole number"),
    ],
)
def test_bad_delays_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        ArmEnv(RandomTargetReach(), observation=ObservationModel(**{field: value}), dt=0.01)


def test_noise_has_the_set_standard_deviation_and_follows_the_seed():
    obs_model = ObservationModel(proprioception_noise=0.02, vision_noise_m=0.005)
    env = ArmEnv(RandomTargetReach(), observation=obs_model, dtype=F64)
    noisy, _ = env.reset(seed=3, options={"batch_size": 4000})
    clean, _ = env.reset(seed=3, options={"batch_size": 4000, "deterministic": True})
    again, _ = env.reset(seed=3, options={"batch_size": 4000})
    torch.testing.assert_close(again, noisy, rtol=0, atol=0)
    d = (noisy - clean)[:, env.task.n_inputs :]
    assert abs(float(d[:, :2].std()) / 0.005 - 1) < 0.05
    assert abs(float(d[:, 2:].std()) / 0.02 - 1) < 0.05
    assert float(d[:, :2].mean()).__abs__() < 3 * 0.005 / math.sqrt(8000)


# ------------------------------------------------------------------ env errors and API
@pytest.fixture(scope="module")
def env():
    return ArmEnv(RandomTargetReach(duration_s=0.05))


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (torch.zeros(2, 8), r"shape \(2, 9\)"),
        (torch.zeros(9), r"shape \(2, 9\)"),
        ([[0.0] * 9] * 2, r"shape \(2, 9\)"),
        (torch.full((2, 9), 1.5), r"in \[0, 1\]"),
        (torch.full((2, 9), -0.1), r"in \[0, 1\]"),
        (torch.full((2, 9), float("nan")), r"in \[0, 1\]"),
    ],
)
def test_bad_actions_are_refused(env, action, match):
    env.reset(seed=0, options={"batch_size": 2})
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_episode_ends_and_must_be_reset(env):
    env.reset(seed=0, options={"batch_size": 2})
    u = torch.full((2, 9), 0.1)
    flags = [env.step(u)[3] for _ in range(env.n_steps)]
    assert flags == [False] * (env.n_steps - 1) + [True]
    with pytest.raises(ValueError, match="call reset"):
        env.step(u)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": 2.5}, "batch_size"),
        ({"colour": 1}, "colour"),
    ],
)
def test_bad_reset_options_are_refused(env, options, match):
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


@pytest.mark.parametrize(
    "task",
    [
        lambda: DelayedCenterOut(center=CenterOutTask(radius_m=0.6)),
        lambda: DelayedCenterOut(center=CenterOutTask(targets_m=((0.3, -0.3), (2.0, 0.0)))),
        lambda: RandomTargetReach(center=CenterOutTask(radius_m=0.5)),
    ],
)
def test_target_outside_the_workspace_is_refused(task):
    with pytest.raises(ValueError, match="outside the reachable workspace"):
        ArmEnv(task())


def test_dt_must_be_a_multiple_of_the_plant_step():
    with pytest.raises(ValueError, match="whole multiple"):
        ArmEnv(RandomTargetReach(), dt=0.0105)


def test_same_seed_same_episode_other_seed_other_targets():
    env = ArmEnv(DelayedCenterOut())
    a, ia = env.reset(seed=5, options={"batch_size": 16})
    b, ib = env.reset(seed=5, options={"batch_size": 16})
    c, ic = env.reset(seed=6, options={"batch_size": 16})
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(ia["trial"].target, ic["trial"].target)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_env_runs_in_the_dtype_and_on_each_device(dtype):
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        env = ArmEnv(CurlFieldReach(duration_s=0.03), dtype=dtype, device=device)
        obs, _ = env.reset(seed=0, options={"batch_size": 2, "field": True})
        obs, cost, *_ = env.step(torch.full((2, 9), 0.2, dtype=dtype, device=device))
        assert obs.dtype == cost.dtype == dtype and obs.device.type == device
        assert obs.shape == (2, env.observation_size) and bool(torch.isfinite(obs).all())


def test_batched_env_does_not_import_gymnasium():
    code = "import sys, neuromotor.envs; assert 'gymnasium' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# ------------------------------------------------------------------ gradients
def test_bptt_gradient_through_the_env_matches_finite_differences():
    env = ArmEnv(CurlFieldReach(duration_s=0.006), observation=QUIET, dt=0.002, dtype=F64)

    def total(u):
        env.reset(seed=0, options={"batch_size": 1, "field": True})
        c = 0
        for k in range(env.n_steps):
            c = c + env.step(u[k])[1].sum()
        return c

    u = (0.2 + 0.5 * torch.rand(env.n_steps, 1, 9, dtype=F64)).requires_grad_()
    assert torch.autograd.gradcheck(total, (u,), eps=1e-6, atol=1e-7, rtol=1e-4)


# ------------------------------------------------------------------ forces in the env
def test_curl_field_acts_only_on_field_trials():
    env = ArmEnv(CurlFieldReach(duration_s=0.2), observation=QUIET, dtype=F64)
    u = torch.zeros(2, 9, dtype=F64)
    u[:, 6:] = 0.6  # elbow flexors: the hand moves

    def path(field):
        env.reset(seed=0, options={"batch_size": 2, "field": field, "target_index": [0, 1]})
        return torch.stack([env.step(u)[4]["hand"] for _ in range(env.n_steps)])

    null, off_again, on = path(False), path(False), path(True)
    torch.testing.assert_close(off_again, null, rtol=0, atol=0)
    assert float((on - null).norm(dim=-1).max()) > 1e-3


def test_hand_step_load_pushes_the_hand_along_the_load():
    task = PostureHold(load_N=20.0, onset_s=0.02, duration_s=0.08)
    env = ArmEnv(task, observation=QUIET, dtype=F64)
    th = torch.tensor([0.0, math.pi / 2, math.pi, 1.25 * math.pi], dtype=F64)
    u = torch.full((4, 9), 0.05, dtype=F64)

    def final(load):
        env.reset(seed=0, options={"batch_size": 4, "direction_rad": th})
        if not load:
            env._hand_load = torch.zeros_like(env._hand_load)
        for _ in range(env.n_steps):
            p = env.step(u)[4]["hand"]
        return p

    d = final(True) - final(False)
    direction = torch.stack([th.cos(), th.sin()], -1)
    cos = (d * direction).sum(-1) / d.norm(dim=-1)
    assert bool((cos > 0.5).all()), cos


def test_joint_step_load_switches_on_at_its_onset():
    task = PostureHold(load_N=0.0, onset_s=0.03, joint_load_Nm=(2.0, -1.0))
    env = ArmEnv(task, observation=QUIET)
    env.reset(seed=0, options={"batch_size": 2})
    taus = []
    for _ in range(5):
        taus.append(env.external_torque())
        env.step(torch.full((2, 9), 0.05))
    assert [bool((t == 0).all()) for t in taus] == [True, True, True, False, False]
    torch.testing.assert_close(taus[3], torch.tensor([[2.0, -1.0]] * 2))


def test_env_step_load_acts_for_its_duration_on_any_task():
    load = StepLoad(joint_torque_Nm=(0.0, 1.5), onset_s=0.02, duration_s=0.02)
    env = ArmEnv(RandomTargetReach(duration_s=0.06), observation=QUIET, load=load)
    env.reset(seed=0, options={"batch_size": 3})
    on = []
    for _ in range(env.n_steps):
        on.append(float(env.external_torque()[0, 1]))
        env.step(torch.full((3, 9), 0.05))
    assert on == [0.0, 0.0, 1.5, 1.5, 0.0, 0.0]


# ------------------------------------------------------------------ tasks
def test_delayed_center_out_go_cue_and_catch_trials():
    task = DelayedCenterOut(delay_range_s=(0.1, 0.3), catch_probability=0.25)
    env = ArmEnv(task)
    _, info = env.reset(seed=0, options={"batch_size": 2000})
    tr = info["trial"]
    catch = tr.catch
    assert abs(float(catch.float().mean()) - 0.25) < 0.03
    assert bool((tr.go_step[catch] == NEVER).all())
    go = tr.go_step[~catch].double() * env.dt
    assert float(go.min()) >= 0.1 - 1e-9 and float(go.max()) <= 0.3 + 1e-9
    targets = task.bind(env.arm).center.targets()
    d = (tr.target[:, None] - targets[None]).norm(dim=-1).min(-1).values
    assert float(d.max()) < 1e-6  # every target is one of the 8
    sched = env._schedule
    k = int(tr.go_step[~catch][0])
    i = int((~catch).nonzero()[0])
    assert sched.inputs[k - 1 : k + 2, i, 2].tolist() == [0.0, 1.0, 1.0]
    torch.testing.assert_close(sched.goal[k - 1, i], tr.start_hand[i])
    torch.testing.assert_close(sched.goal[k, i], tr.target[i])
    j = int(catch.nonzero()[0])
    torch.testing.assert_close(sched.goal[:, j], tr.start_hand[j].expand(env.n_steps + 1, 2))
    assert float(sched.inputs[:, j, 2].abs().max()) == 0.0
    rel = (tr.target - tr.start_hand) / task.center.radius_m
    torch.testing.assert_close(sched.inputs[5, :, :2], rel)


def test_reach_cost_of_a_step():
    """The env's cost: w_p ||p - goal||^2 + w_u mean(u^2), plus gamma2 ||v||^2 on the last."""
    w = ReachCost(position=2.0, effort=0.1, final_speed_s2=0.3)
    env = ArmEnv(RandomTargetReach(duration_s=0.03, cost_weights=w), observation=QUIET, dtype=F64)
    _, info = env.reset(seed=0, options={"batch_size": 3})
    target = info["trial"].target
    u = torch.full((3, 9), 0.2, dtype=F64)
    for _ in range(env.n_steps):
        _, cost, _, last, si = env.step(u)
        want = 2.0 * (si["hand"] - target).square().sum(-1) + 0.1 * 0.04
        if last:
            want = want + 0.3 * si["hand_velocity"].square().sum(-1)
        torch.testing.assert_close(cost, want)


def test_random_targets_are_uniform_on_the_disk():
    env = ArmEnv(RandomTargetReach())
    _, info = env.reset(seed=1, options={"batch_size": 20000})
    tr = info["trial"]
    r = (tr.target - tr.start_hand).norm(dim=-1) / env.task.center.radius_m
    assert float(r.max()) <= 1.0 + 1e-6
    # uniform on a disk: r^2 is uniform on [0, 1]: mean 1/2, P(r < 1/2) = 1/4
    assert abs(float((r**2).mean()) - 0.5) < 0.01
    assert abs(float((r < 0.5).float().mean()) - 0.25) < 0.01


def test_paper_task_is_the_open_loop_task_and_its_loss():
    env = ArmEnv(PaperCenterOut(), dt=0.001, observation=QUIET)
    center = env.task.center
    assert env.n_steps == 270  # the execution period
    obs, info = env.reset(seed=0, options={"batch_size": 8})
    tr = info["trial"]
    torch.testing.assert_close(tr.target, center.targets())
    torch.testing.assert_close(obs[:, :2], center.input(tr.target))
    assert center.start_posture_rad == CenterOutTask().start_posture_rad
    u = torch.full((8, 9), 0.05)
    for _ in range(env.n_steps - 1):
        assert float(env.step(u)[1].abs().max()) == 0.0
    _, cost, _, last, step_info = env.step(u)
    assert last
    want = center.loss(step_info["hand"], step_info["hand_velocity"], tr.target)
    torch.testing.assert_close(cost, want)


def test_curl_schedule():
    assert curl_schedule(2, 3, 1) == [False, False, True, True, True, False]
    with pytest.raises(ValueError, match="n_field"):
        curl_schedule(1, -1, 0)


# ------------------------------------------------------------------ controllers
def test_gru_policy_learns_by_bptt_through_the_env():
    torch.manual_seed(0)
    env = ArmEnv(RandomTargetReach(duration_s=0.08), observation=QUIET)
    policy = GRUPolicy(env.observation_size, hidden_size=16)

    def evaluate():
        with torch.no_grad():
            return float(rollout_policy(env, policy, 16, seed=123)[0].mean())

    before = evaluate()
    out = train_policy(env, policy, PolicyTrainingConfig(iterations=12, batch_size=8, lr=1e-2),
                       progress=False)  # fmt: skip
    after = evaluate()
    assert len(out["cost"]) == 12 and out["seconds"] > 0
    assert after < 0.85 * before, (before, after)


# ------------------------------------------------------------------ measures
def test_perpendicular_deviation_of_a_half_circle_is_its_radius_with_its_side():
    from neuromotor.envs.train import perpendicular_deviation

    th = torch.linspace(0, math.pi, 101, dtype=F64)
    start = torch.tensor([[0.0, 0.0], [0.0, 0.0]], dtype=F64)
    target = torch.tensor([[0.2, 0.0], [0.2, 0.0]], dtype=F64)
    left = torch.stack([0.1 - 0.1 * th.cos(), 0.1 * th.sin()], -1)  # bulges to +y: the left
    hands = torch.stack([left, left * torch.tensor([1.0, -1.0], dtype=F64)], 1)
    d = perpendicular_deviation(hands, start, target)
    torch.testing.assert_close(d, torch.tensor([0.1, -0.1], dtype=F64))


def test_return_time_after_a_load():
    from neuromotor.envs.train import return_time

    dist = torch.tensor(
        [[0.0, 0.0, 0.0], [0.001, 0.01, 0.0], [0.002, 0.008, 0.02], [0.001, 0.004, 0.03]],
        dtype=F64,
    )  # steps 0..3, onset at step 1, dt 0.1 s
    t = return_time(dist, onset=1, dt=0.1)
    assert t[0] == 0.0 and abs(float(t[1]) - 0.2) < 1e-12 and math.isinf(float(t[2]))


def test_policy_saves_and_loads(tmp_path):
    from neuromotor.envs.controllers import load_policy, save_policy

    torch.manual_seed(1)
    policy = GRUPolicy(23, hidden_size=8)
    save_policy(tmp_path / "run", policy, {"task": "posture"})
    loaded, meta = load_policy(tmp_path / "run")
    obs, h = torch.randn(3, 23), torch.randn(3, 8)
    torch.testing.assert_close(loaded(obs, h)[0], policy(obs, h)[0], rtol=0, atol=0)
    assert meta == {"task": "posture"}
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt"):
        load_policy(tmp_path / "bad")
    with pytest.raises(ValueError, match="no policy checkpoint"):
        load_policy(tmp_path / "none")


@pytest.mark.parametrize("batch", [2, 20])
def test_env_without_forces_follows_the_arms_rollout(batch):
    """Null field and no load: the env's states are the plant's own rollout, plant step for
    plant step (batch-first and, from 16 samples, batch-last; the geometry carried over)."""
    env = ArmEnv(CurlFieldReach(duration_s=0.04), observation=QUIET, dt=0.002, dtype=F64)
    env.reset(seed=0, options={"batch_size": batch, "field": False})
    s0 = env.state
    g = torch.Generator().manual_seed(9)
    u = torch.rand(env.n_steps, batch, 9, generator=g, dtype=F64)
    for k in range(env.n_steps):
        env.step(u[k])
    want = env.arm.rollout(s0, u.repeat_interleave(2, 0), record=True).final_state
    torch.testing.assert_close(env.state.q, want.q, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(env.state.qd, want.qd, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize(
    ("task", "keys"),
    [
        (PostureHold(duration_s=0.03, onset_s=0.01), {"return_time_s", "peak_excursion_mm"}),
        (DelayedCenterOut(duration_s=0.03, delay_range_s=(0.0, 0.01)), {"catch_excursion_mm"}),
        (RandomTargetReach(duration_s=0.02), {"final_error_mm"}),
    ],
)
def test_measures_of_each_task_run(task, keys):
    from neuromotor.envs.train import measure

    env = ArmEnv(task)
    out = measure(env, GRUPolicy(env.observation_size, hidden_size=4))
    assert keys <= set(out) and all(math.isfinite(v) or math.isinf(v) for v in out.values())


def test_eager_context_runs_a_compiled_env_without_compiling():
    env = ArmEnv(RandomTargetReach(duration_s=0.02), observation=QUIET, compile=True)
    plain = ArmEnv(RandomTargetReach(duration_s=0.02), observation=QUIET)
    u = torch.full((3, 9), 0.2)
    with env.eager():
        a, _ = env.reset(seed=0, options={"batch_size": 3})
        a = env.step(u)[0]
    assert env.stepper.use_compiled  # restored
    plain.reset(seed=0, options={"batch_size": 3})
    torch.testing.assert_close(a, plain.step(u)[0], rtol=0, atol=0)
