"""A tiny training run of the human-like task: the costs in the checkpoint, the measures in every
result file, resuming, and the experiment's table and rows."""

from __future__ import annotations

import json
import os
import signal

import pytest
import torch

from neuromotor.analysis.evaluation import evaluate
from neuromotor.experiments import human_like
from neuromotor.learning.node_perturbation import AdamStep, NodePerturbationConfig
from neuromotor.training import TrainingConfig, TrainingInterrupted, load_checkpoint, train
from neuromotor.trajectory import TrajectoryCost

MEASURES = ("linearity", "speed_profile_r2", "speed_peaks", "final_speed_mps")


@pytest.fixture(scope="module")
def human_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("human")
    config = TrainingConfig.human_like(
        learner=NodePerturbationConfig(sigma=0.1, step=AdamStep(lr=1e-2), noise_draws=2),
        episodes=48,
        eval_every=24,
        seed=1,
        floor_iterations=2,  # the first evaluates the learned states, the second a step
        compile_plant=False,
    )
    return config, out, train(config, out, progress=False, figures=False)


def test_the_costs_are_recorded_in_the_checkpoint(human_run):
    config, out, metrics = human_run
    stored, _ = load_checkpoint(out)
    assert stored == config and stored.task.trajectory == TrajectoryCost()
    assert metrics["config"]["task"]["trajectory"]["type"] == "TrajectoryCost"


def test_metrics_carry_the_measures_and_the_trajectory_loss(human_run):
    _, out, metrics = human_run
    on_disk = json.loads((out / "metrics.json").read_text())
    for k in MEASURES:
        assert len(on_disk[k]) == 8
    assert {"mean_linearity", "mean_speed_profile_r2", "reach_summary"} <= set(on_disk)
    # the task's loss is eq. (32) plus the trajectory terms
    assert len(on_disk["trajectory_loss"]) == 8
    pairs = zip(on_disk["trajectory_loss"], on_disk["final_loss"], strict=True)
    assert all(0 < t < loss for t, loss in pairs)
    assert "mean_trajectory_loss" in on_disk["eval_curve"][-1]
    # the floor near the learned states optimizes the same loss
    assert on_disk["exec_floor_reach_summary"]["reaches"] == 8
    assert sum(on_disk["exec_floor_loss"]) < sum(on_disk["final_loss"])


def test_evaluate_reports_the_measures(human_run, tmp_path):
    _, out, metrics = human_run
    csv = tmp_path / "t.csv"
    csv.write_text("x_m,y_m\n" + "".join(f"{x!r},{y!r}\n" for x, y in metrics["targets_m"][:3]))
    res = evaluate(out, csv, tmp_path / "r.json")
    for k in MEASURES:
        assert res[k] == pytest.approx(metrics[k][:3], rel=1e-4, abs=1e-6)
    assert res["trajectory_loss"] == pytest.approx(metrics["trajectory_loss"][:3], rel=1e-4)


def test_interrupted_and_resumed_run_ends_with_the_same_weights(human_run, tmp_path):
    config, out, straight = human_run

    def interrupt(loop):
        if loop["updates"] == 1:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(TrainingInterrupted):
        train(config, tmp_path / "b", progress=False, figures=False, callback=interrupt)
    resumed = train(config, tmp_path / "b", resume=True, progress=False, figures=False)
    a, b = load_checkpoint(out)[1], load_checkpoint(tmp_path / "b")[1]
    for name in ("J_p", "B_p", "b_p"):
        assert torch.equal(a["network"][name], b["network"][name])
    assert resumed["loss_curve"] == straight["loss_curve"]
    assert resumed["trajectory_loss"] == straight["trajectory_loss"]


def _fake_results():
    def block(lin, r2, peaks, err, speed):
        return {
            "mean_linearity": lin,
            "mean_speed_profile_r2": r2,
            "single_peak": peaks,
            "mean_error_mm": err,
            "mean_final_speed_mps": speed,
            "train_time_min": 12.0,
        }

    return {
        "human_like": {
            "paper": {0: block(0.18, 0.19, 6, 0.96, 0.039), 1: block(0.12, 0.64, 7, 0.41, 0.03)},
            "paper_new_targets": {0: block(0.2, 0.1, 30, 2.0, 0.05)},
            "human": {0: block(0.05, 0.95, 8, 0.8, 0.01)},
            "human_new_targets": {0: block(0.08, 0.9, 40, 0.9, 0.01)},
            "floor": {
                0: {
                    "summary": {
                        "mean_linearity": 0.01,
                        "mean_speed_profile_r2": 0.99,
                        "single_peak_reaches": 8,
                        "mean_final_error_mm": 0.1,
                    },
                    "iterations": 30,
                    "wall_time_s": 100.0,
                }
            },  # fmt: skip
            "goals": human_like.GOALS,
        }
    }


def test_rows_and_table():
    r = _fake_results()
    rows = human_like.rows(r, None)
    assert [row.meets for row in rows] == [None, True, True, None]
    assert "0.180, 0.120" in rows[0].measured
    table = human_like.measures_table(r["human_like"])
    assert "| linearity, mean over A-H | 0.150 (0.180, 0.120) | 0.050 | <= 0.10 |" in table
    r["human_like"]["human"][0]["mean_error_mm"] = 1.2  # one mark missed: not met
    assert human_like.rows(r, None)[1].meets is False


def test_settings_are_checked():
    with pytest.raises(ValueError, match="floor_iterations"):
        human_like.Settings(floor_iterations=-1)
    with pytest.raises(ValueError, match="popsize"):
        human_like.Settings(popsize=1)


def test_figures_are_written(tmp_path):
    import numpy as np

    from neuromotor.analysis.reach import minimum_jerk_fraction, minimum_jerk_speed
    from neuromotor.plotting.reach import plot_reaches_side_by_side, plot_speed_profiles

    t = np.linspace(0, 0.27, 271)
    tau = torch.tensor((t - 0.02) / 0.2)
    angles = np.arange(8) * np.pi / 4
    start = np.array([0.3, 0.1])
    targets = start + 0.14 * np.stack([np.cos(angles), np.sin(angles)], -1)
    frac = minimum_jerk_fraction(tau).numpy()
    paths = start + frac[:, None, None] * (targets - start)
    speed = np.repeat((minimum_jerk_speed(tau).numpy() * 0.14 / 0.2)[:, None], 8, 1)
    names = list("ABCDEFGH")
    plot_reaches_side_by_side({"a": paths, "b": paths}, targets, start, names, tmp_path / "r.png")
    plot_speed_profiles(t, {"a": speed, "b": 0.9 * speed}, names, tmp_path / "s.png")
    assert (tmp_path / "r.png").stat().st_size > 1000 and (tmp_path / "s.png").stat().st_size > 1000
