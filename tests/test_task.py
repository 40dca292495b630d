"""Tests of the center-out task: targets, input normalization, loss eq. (32), workspace, files."""

from __future__ import annotations

import json
import math

import pytest
import torch

from neuromotor.plant.kinematics import HandKinematics
from neuromotor.task import TARGET_NAMES, CenterOutTask
from neuromotor.units import DEG

F64 = torch.float64


@pytest.fixture(scope="module")
def kin() -> HandKinematics:
    return HandKinematics()


@pytest.fixture(scope="module")
def task(kin) -> CenterOutTask:
    return CenterOutTask(kin)


def test_start_hand_is_forward_kinematics(task, kin):
    q = torch.tensor([[50.0, 90.0]], dtype=F64) * DEG
    assert torch.allclose(task.start_hand(dtype=F64), kin.position(q)[0], atol=1e-15)
    assert task.start_posture().dtype == torch.get_default_dtype()


@pytest.mark.parametrize("k", range(8))
def test_targets_on_circle_counter_clockwise_from_anterior(task, k):
    d = task.targets(dtype=F64)[k] - task.start_hand(dtype=F64)
    angle = k * 45.0 * DEG  # A straight anterior (+x), C superior (+y), E posterior, G inferior
    assert d.tolist() == pytest.approx([0.14 * math.cos(angle), 0.14 * math.sin(angle)], abs=1e-12)
    assert task.target_names[k] == TARGET_NAMES[k]


def test_targets_reached_by_inverse_kinematics_inside_margin(task, kin):
    targets = task.targets(dtype=F64)
    q, residual = task.inverse(targets)
    assert float(residual.max()) < 1e-9
    assert torch.allclose(kin.position(q), targets, atol=1e-9)
    lo, hi = task.allowed_range_rad
    assert bool(
        (q >= torch.tensor(lo, dtype=F64)).all() and (q <= torch.tensor(hi, dtype=F64)).all()
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_input_is_normalized_displacement(task, dtype):
    targets = task.targets(dtype=dtype)
    u = task.input(targets)
    assert u.dtype == dtype
    assert torch.allclose(u.norm(dim=-1), torch.ones(8, dtype=dtype), atol=1e-5)
    assert u[0].tolist() == pytest.approx([1.0, 0.0], abs=1e-5)  # A
    assert u[2].tolist() == pytest.approx([0.0, 1.0], abs=1e-5)  # C
    assert task.input(task.start_hand(dtype=dtype).unsqueeze(0)).abs().max() == 0


@pytest.mark.parametrize(
    "dp, v, expected_m2",
    [
        ((1e-3, 0.0), (0.0, 0.0), 1e-6),  # 1 mm off, at rest: 1e-6 m^2
        ((0.0, 0.0), (0.01, 0.01), 0.005 * 2e-4),  # at the target, moving at 14.1 mm/s
        ((0.003, -0.004), (0.0, 0.1), 25e-6 + 0.005 * 0.01),
    ],
)
def test_loss_eq32(task, dp, v, expected_m2):
    targets = task.targets(dtype=F64)[:1]
    p = targets + torch.tensor([dp], dtype=F64)
    loss = task.loss(p, torch.tensor([v], dtype=F64), targets)
    assert loss.shape == (1,)
    assert float(loss[0]) == pytest.approx(expected_m2, rel=1e-12)


def test_speed_and_position_weights_balance(task):
    # gamma2 = 0.005 s^2: 1 mm error costs as much as a speed of sqrt(1e-6 / 0.005) = 14.1 mm/s
    t = torch.zeros(2, 2, dtype=F64)
    p = torch.tensor([[1e-3, 0.0], [0.0, 0.0]], dtype=F64)
    v = torch.tensor([[0.0, 0.0], [0.0, math.sqrt(1e-6 / 0.005)]], dtype=F64)
    loss = task.loss(p, v, t)
    assert float(loss[0]) == pytest.approx(float(loss[1]), rel=1e-12)


def test_final_error_mm(task):
    t = torch.tensor([[0.3, 0.1], [0.0, 0.0]], dtype=F64)
    p = t + torch.tensor([[0.003, 0.004], [0.0, -0.0125]], dtype=F64)
    assert task.final_error_mm(p, t).tolist() == pytest.approx([5.0, 12.5], abs=1e-9)


def test_unreachable_target_is_named(task, kin):
    far = task.start_hand(dtype=F64) + torch.tensor([0.8, 0.0], dtype=F64)
    with pytest.raises(ValueError, match=r"target 0 at \[.*\] m .*no joint angles reach it.*"):
        task.check_reachable(far.unsqueeze(0))
    # inside the joint ranges but inside the 5 deg margin of the elbow limit (130 deg)
    near_limit = kin.position(torch.tensor([[60.0, 128.0]], dtype=F64) * DEG)
    ok = task.targets(dtype=F64)[:2]
    with pytest.raises(ValueError, match=r"target 2 .*needs joint angles \(60.0, 128.0\) deg"):
        task.check_reachable(torch.cat([ok, near_limit]))
    task.check_reachable(ok)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"radius_m": 0.4}, "outside the reachable workspace"),
        ({"start_posture_rad": (50 * DEG, 128 * DEG)}, "start posture .* outside"),
        ({"radius_m": 0.0}, "radius_m"),
        ({"gamma2_s2": -1.0}, "gamma2_s2"),
        ({"n_targets": 0}, "n_targets"),
        ({"baseline_activation": 0.0}, "baseline_activation"),
        ({"joint_margin_rad": 70 * DEG}, "joint_margin_rad"),
    ],
)
def test_bad_task_configuration(kin, kwargs, match):
    with pytest.raises(ValueError, match=match):
        CenterOutTask(kin, **kwargs)


def test_kinematics_must_be_hand_kinematics():
    with pytest.raises(ValueError, match="HandKinematics"):
        CenterOutTask(torch.nn.Linear(2, 2))


@pytest.mark.parametrize(
    "call",
    [
        lambda t: t.input(torch.zeros(8, 3)),
        lambda t: t.input(torch.zeros(2)),
        lambda t: t.loss(torch.zeros(8, 2), torch.zeros(8, 3), torch.zeros(8, 2)),
        lambda t: t.loss(torch.zeros(4, 2), torch.zeros(8, 2), torch.zeros(8, 2)),
    ],
)
def test_bad_shapes(task, call):
    with pytest.raises(ValueError, match=r"shape"):
        call(task)


def test_to_dict_is_json(task):
    d = json.loads(json.dumps(task.to_dict()))
    assert d["radius_m"] == 0.14 and d["gamma2_s2"] == 0.005 and "kinematics" not in d
    assert d["start_posture_rad"] == pytest.approx([50 * DEG, 90 * DEG])


# ---------------------------------------------------------------------- targets files
def test_read_xy_csv(task, tmp_path):
    targets = task.targets(dtype=F64)[:3]
    f = tmp_path / "t.csv"
    f.write_text("x_m,y_m\n" + "\n".join(f"{x!r},{y!r}" for x, y in targets.tolist()) + "\n")
    got = task.read_targets_csv(f, dtype=F64)
    assert torch.allclose(got, targets, atol=1e-15)
    assert task.read_targets_csv(f).dtype == torch.get_default_dtype()


def test_read_angle_radius_csv(task, tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("angle_deg,radius_m\n0,0.14\n90,0.07\n\n225, 0.14\n")
    got = task.read_targets_csv(f, dtype=F64) - task.start_hand(dtype=F64)
    c = math.sqrt(0.5) * 0.14
    want = torch.tensor([[0.14, 0.0], [0.0, 0.07], [-c, -c]], dtype=F64)
    assert torch.allclose(got, want, atol=1e-12)
    # the eight targets A-H written as angles read back as targets()
    f.write_text("angle_deg,radius_m\n" + "".join(f"{45 * k},0.14\n" for k in range(8)))
    assert torch.allclose(task.read_targets_csv(f, dtype=F64), task.targets(dtype=F64), atol=1e-12)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "is empty"),
        ("\n\n", "is empty"),
        ("x_m,y_m\n", "header but no targets"),
        ("x,y\n0.3,0.1\n", r"columns \['x', 'y'\]; allowed are 'x_m,y_m' or 'angle_deg,radius_m'"),
        ("x_m,y_m\n0.3,abc\n", "line 2: .* is not two numbers"),
        ("x_m,y_m\n0.3,0.1,0.2\n", "line 2: .* must be two finite numbers"),
        ("x_m,y_m\n0.3,nan\n", "line 2: .* must be two finite numbers"),
        ("angle_deg,radius_m\n0,-0.1\n", "radius_m must be >= 0"),
        ("angle_deg,radius_m\n0,0.14\n30,0.6\n", "target 1 .* outside the reachable workspace"),
    ],
)
def test_bad_targets_files(task, tmp_path, text, match):
    f = tmp_path / "t.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        task.read_targets_csv(f)


def test_missing_targets_file(task, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        task.read_targets_csv(tmp_path / "none.csv")
