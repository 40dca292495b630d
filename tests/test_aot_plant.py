"""The plant compiled ahead of time (AOTInductor) for one batch size."""

from __future__ import annotations

import pytest
import torch

from neuromotor.generalization.aot_plant import aot_package_path, aot_plant
from neuromotor.plant.arm import Arm
from neuromotor.plant.muscle import ThelenMuscles

BATCH = 4


def _start(arm: Arm, batch: int = BATCH):
    q = torch.tensor([[0.6, 1.2]]).expand(batch, 2).clone()
    return arm.rest_state(q, activation=0.05)


def test_no_package_and_no_build_leaves_the_arm_eager(tmp_path):
    arm = Arm()
    assert aot_plant(arm, _start(arm), build=False, path=tmp_path / "missing.pt2") is None
    assert arm._compiled is None


def test_the_package_path_depends_on_the_batch_the_dtype_and_the_arm():
    a, b = Arm(), Arm()
    p = aot_package_path(a, 40, torch.float32)
    assert p == aot_package_path(b, 40, torch.float32)
    assert p != aot_package_path(a, 41, torch.float32)
    assert p != aot_package_path(a, 40, torch.float64)
    assert p != aot_package_path(a, 40, torch.float32, chunk_steps=5)
    b.skeleton.register_buffer("_probe", torch.ones(1))  # another buffer: another arm
    assert p != aot_package_path(b, 40, torch.float32)


def test_bad_arguments_raise(tmp_path):
    arm = Arm()
    with pytest.raises(ValueError, match="chunk_steps"):
        aot_plant(arm, _start(arm), chunk_steps=0, path=tmp_path / "x.pt2")
    odd = Arm(muscles=type("OtherMuscles", (ThelenMuscles,), {})())
    with pytest.raises(ValueError, match="batch-last"):
        aot_plant(odd, _start(odd), path=tmp_path / "x.pt2")


@pytest.mark.slow
def test_the_compiled_rollout_is_the_eager_one_and_other_batches_stay_eager(tmp_path):
    """Builds a package (minutes of CPU): float32 rounding only; another batch runs eagerly."""
    arm = Arm()
    u = torch.rand(20, BATCH, arm.n_muscles, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        want = arm.rollout(_start(arm), u, record=False)
        path = aot_plant(arm, _start(arm), chunk_steps=10, path=tmp_path / "p.pt2")
        assert path is not None and arm._compiled is not None
        got = arm.rollout(_start(arm), u, record=False)
        torch.testing.assert_close(got.q, want.q, rtol=0, atol=1e-5)
        small = arm.rollout(_start(arm, 2), u[:, :2], record=False)  # not the package's batch
    with torch.no_grad(), arm.eager():
        eager_small = arm.rollout(_start(arm, 2), u[:, :2], record=False)
    torch.testing.assert_close(small.q, eager_small.q, rtol=0, atol=1e-6)


class _FakeLoader:
    """Stands in for AOTInductor's loader: returns the state unchanged for any batch (a real
    package, too, checks no shapes)."""

    def __init__(self, *args):
        self.calls = 0

    def boxed_run(self, inputs):
        self.calls += 1
        return [x.clone() for x in inputs[:3]]


def test_only_the_packages_batch_runs_the_package(tmp_path, monkeypatch):
    monkeypatch.setattr(torch._C._aoti, "AOTIModelPackageLoader", _FakeLoader)
    path = tmp_path / "p.pt2"
    path.write_bytes(b"")
    arm = Arm()
    u = torch.rand(20, BATCH, arm.n_muscles, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        want_small = arm.rollout(_start(arm, 2), u[:, :2], record=False)
        assert aot_plant(arm, _start(arm), chunk_steps=10, path=path) == path
        got = arm.rollout(_start(arm), u, record=False)  # the fake package: nothing moves
        small = arm.rollout(_start(arm, 2), u[:, :2], record=False)  # eager
    torch.testing.assert_close(got.q, _start(arm).q, rtol=0, atol=0)
    torch.testing.assert_close(small.q, want_small.q, rtol=0, atol=0)
