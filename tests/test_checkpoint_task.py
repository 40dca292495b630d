"""Commands that load a run rebuild the run's own task: start posture and explicit targets.

One tiny run (one BPTT update) is trained on another start posture and three explicit targets;
``evaluate``, ``generalize``, ``fault-tolerance`` and the reproduction's evaluation of untrained
targets must all use that posture and those targets, not the default circle around S.
"""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from neuromotor.plant.kinematics import HandKinematics
from neuromotor.task import CenterOutTask
from neuromotor.training import TrainingConfig, load_trained, train
from neuromotor.units import DEG

POSTURE_DEG = (48.0, 88.0)
OFFSETS_M = ((0.06, 0.0), (0.0, 0.06), (-0.05, -0.03))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(run dir, start hand p_S of the run's posture, its explicit targets)."""
    task = CenterOutTask(start_posture_rad=tuple(v * DEG for v in POSTURE_DEG))
    p_S = task.bind(HandKinematics()).start_hand(dtype=torch.float64)
    targets = tuple((float(p_S[0]) + dx, float(p_S[1]) + dy) for dx, dy in OFFSETS_M)
    task = CenterOutTask(start_posture_rad=task.start_posture_rad, targets_m=targets)
    config = TrainingConfig.make(
        "bptt",
        episodes=3,
        eval_every=3,
        checkpoint_every=None,
        floor_iterations=0,
        compile_plant=False,
        task=task,
    )
    out = tmp_path_factory.mktemp("posture-run")
    train(config, out, progress=False, figures=False)
    return out, p_S, torch.tensor(targets, dtype=torch.float64)


def _default_start() -> torch.Tensor:
    return CenterOutTask().bind(HandKinematics()).start_hand(dtype=torch.float64)


def test_the_checkpoint_rebuilds_the_task(run):
    out, p_S, targets = run
    assert float((p_S - _default_start()).norm()) > 0.005  # another start than S
    config, setup, _ = load_trained(out)
    assert config.task.targets_m is not None and config.task.n_targets == 3
    torch.testing.assert_close(setup.targets.double(), targets, rtol=0, atol=1e-7)
    q = setup.reacher.start_state(1).q[0].double()
    torch.testing.assert_close(q, torch.tensor(POSTURE_DEG, dtype=torch.float64) * DEG)
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["final_error_mm"]) == 3 and metrics["target_names"] == ["A", "B", "C"]


def test_evaluate_measures_directions_from_the_runs_start(run, tmp_path):
    from neuromotor.analysis.evaluation import evaluate

    out, p_S, _ = run
    csv = tmp_path / "t.csv"
    csv.write_text("angle_deg,radius_m\n0,0.05\n90,0.04\n")
    r = evaluate(out, csv, tmp_path / "eval.json")
    want = p_S + torch.tensor([[0.05, 0.0], [0.0, 0.04]], dtype=torch.float64)
    torch.testing.assert_close(
        torch.tensor(r["targets_m"], dtype=torch.float64), want, rtol=0, atol=1e-6
    )


def test_generalize_spans_the_runs_learned_targets(run, tmp_path):
    from neuromotor.generalization.experiment import generalize

    out, p_S, targets = run
    csv = tmp_path / "t.csv"
    csv.write_text("angle_deg,radius_m\n30,0.03\n")
    # three learned states: a latent space of rho <= 2 for the library and the gradient search
    r = generalize(
        out, csv, tmp_path / "gen", iterations=1, popsize=2, latent_dim=2, sweep=16, figures=False
    )
    assert r["latent"]["basis"] == ["A", "B", "C"]
    torch.testing.assert_close(
        torch.tensor(r["latent"]["basis_targets_m"], dtype=torch.float64),
        targets,
        rtol=0,
        atol=1e-7,
    )
    want = p_S + 0.03 * torch.tensor([3**0.5 / 2, 0.5], dtype=torch.float64)  # 30 deg
    torch.testing.assert_close(
        torch.tensor(r["targets"][0]["target_m"], dtype=torch.float64), want, rtol=0, atol=1e-9
    )


def test_fault_tolerance_uses_the_runs_targets(run, tmp_path):
    from neuromotor.analysis.fault_tolerance import fault_tolerance

    out, _, targets = run
    r = fault_tolerance(
        out, tmp_path / "ft", norms=(0.5,), n_targets=1, signs="positive", figures=False
    )
    assert r["targets"] == ["A"]
    torch.testing.assert_close(
        torch.tensor(r["targets_m"], dtype=torch.float64), targets[:1], rtol=0, atol=1e-7
    )


def test_the_reproductions_evaluation_uses_the_runs_start(run, tmp_path):
    """The untrained-targets step evaluates the main run's checkpoint with its own task."""
    from neuromotor.experiments import untrained_targets
    from neuromotor.experiments._context import Context
    from neuromotor.reproduce import ReproduceSettings

    out, p_S, _ = run
    ctx = Context(tmp_path, ReproduceSettings.quick(), lambda _: None, False, torch.device("cpu"))
    shutil.copytree(out, ctx.main_run(0))
    r = untrained_targets.run(ctx)
    res = json.loads((tmp_path / "fig6" / "seed0.json").read_text())
    d = torch.tensor(res["targets_m"], dtype=torch.float64) - p_S
    # the targets are in the run's float32 (ulp 1.5e-8 m at 0.14 m; measured up to 2.6e-8 m); a
    # wrong start would put them millimetres off the circle
    assert d.norm(dim=-1).tolist() == pytest.approx([0.14] * r["n_targets"], abs=1e-7)
