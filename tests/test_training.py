"""Tests of the training loop: configuration, a small run, checkpoints, resuming, evaluation.

These run the paper-sized networks (N = 200, 101 + 270 steps) on tiny budgets.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal

import pytest
import torch

from neuromotor.analysis.evaluation import evaluate
from neuromotor.learning import (
    AdamStep,
    BPTTConfig,
    NodePerturbationConfig,
    PlainStep,
    RunningBaseline,
)
from neuromotor.networks import ExecutionInit, OneRNN, PreparationInit
from neuromotor.training import (
    TrainingConfig,
    TrainingInterrupted,
    build,
    load_checkpoint,
    load_config,
    train,
)

TINY_NP = NodePerturbationConfig(sigma=1.0, step=AdamStep(lr=3e-3), noise_draws=2)
SEQUENTIAL = NodePerturbationConfig(
    sigma=1.0, step=PlainStep(eta=0.05), baseline=RunningBaseline(0.33), sequential=True
)


def _quiet(config, out_dir, **kw):
    return train(config, out_dir, progress=False, **kw)


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    "config",
    [
        TrainingConfig(),
        TrainingConfig.make("bptt", network="one-rnn", seed=3, episodes=80),
        TrainingConfig(learner=SEQUENTIAL, exec_init=ExecutionInit.table2(), noise_in_drive=False),
    ],
)
def test_config_json_round_trip(config):
    d = json.loads(json.dumps(config.to_dict()))
    assert TrainingConfig.from_dict(d) == config


def test_config_records_the_execution_init_by_value():
    d = TrainingConfig().to_dict()
    assert d["exec_init"]["type"] == "ExecutionInit"
    assert d["exec_init"]["spectral_radius"] == ExecutionInit.default().spectral_radius


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"network": "three-rnn"}, "network"),
        ({"episodes": 0}, "episodes"),
        ({"seed": -1}, "seed"),
        ({"eval_every": 0}, "eval_every"),
        ({"checkpoint_every": 0}, "checkpoint_every"),
        ({"stop_at_error_mm": 0.0}, "stop_at_error_mm"),
        ({"learner": "bptt"}, "learner"),
        ({"exec_init": None}, "exec_init"),
        ({"noise_in_drive": 1}, "noise_in_drive"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrainingConfig(**kwargs)


def test_make_rejects_unknown_method():
    with pytest.raises(ValueError, match="method"):
        TrainingConfig.make("evolution")


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d["learner"].update(type="Evolution"), "learner: expected a type among"),
        (lambda d: d.update(colour="blue"), "unknown TrainingConfig field"),
        (lambda d: d["learner"].update(sigma=-1.0), "sigma"),
    ],
)
def test_from_dict_rejects_bad_dicts(mutate, match):
    d = TrainingConfig().to_dict()
    mutate(d)
    with pytest.raises(ValueError, match=match):
        TrainingConfig.from_dict(d)


def test_one_rnn_starts_from_the_two_rnn_pair():
    two = build(TrainingConfig(seed=5))
    one = build(TrainingConfig(seed=5, network="one-rnn"))
    assert isinstance(one.net, OneRNN) and one.reacher.exec_net is one.net
    assert torch.equal(one.net.J_p, two.exec_net.J_e)
    assert torch.equal(one.net.B_p, two.net.B_p)


def test_one_rnn_run_updates_the_shared_recurrent_weights(tmp_path):
    config = TrainingConfig(
        learner=TINY_NP,
        network="one-rnn",
        episodes=24,
        eval_every=24,
        compile_plant=False,
        floor_iterations=0,
    )
    metrics = _quiet(config, tmp_path, figures=False)
    assert metrics["network"] == "one-rnn" and metrics["episodes"] == 24
    _, ckpt = load_checkpoint(tmp_path)
    start = build(config)
    assert not torch.equal(ckpt["network"]["J_p"], start.net.J_p)  # J = J_p = J_e learned
    assert torch.equal(ckpt["network"]["V_e"], start.net.V_e)  # the readout stays fixed


# ---------------------------------------------------------------------- a small run
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    config = TrainingConfig(
        learner=NodePerturbationConfig(
            sigma=0.1, step=AdamStep(lr=1e-2, J_p_lr_factor=0.1), noise_draws=2
        ),
        episodes=240,
        eval_every=120,
        seed=2,
        prep_init=PreparationInit.table1(),  # fixed here: library default changes do not move it
        floor_iterations=2,
        compile_plant=False,
    )
    return config, out, _quiet(config, out)


def test_small_run_lowers_the_loss_and_writes_metrics(small_run):
    config, out, metrics = small_run
    assert metrics["episodes"] == 240 and metrics["updates"] == 10  # 8 x (2 noisy + 1 free)
    curve = metrics["loss_curve"]
    assert [e for e, _ in curve] == [0, 120, 240]
    assert curve[-1][1] < 0.75 * curve[0][1]
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    err = metrics["final_error_mm"]
    assert len(err) == 8 and len(metrics["targets_m"]) == 8
    assert metrics["mean_error_mm"] == pytest.approx(sum(err) / 8, rel=1e-6)
    std = math.sqrt(sum((e - metrics["mean_error_mm"]) ** 2 for e in err) / 8)
    assert metrics["std_error_mm"] == pytest.approx(std, rel=1e-4)
    assert metrics["seed"] == 2 and metrics["wall_time_s"] > 0
    # the floor near the learned states: LM from them lowers the error of the fixed network
    assert len(metrics["exec_floor_mm"]) == 8
    assert metrics["exec_floor_mean_mm"] < metrics["mean_error_mm"]
    assert {"J_p_fro", "x0_mean_norm"} <= set(metrics["norms"])
    for name in ("fig4_learning.png", "fig5_potentials.png", "checkpoint.pt"):
        assert (out / name).stat().st_size > 1000


def test_checkpoint_round_trip_and_evaluate(small_run, tmp_path):
    config, out, metrics = small_run
    stored, ckpt = load_checkpoint(out)
    assert stored == config and load_config(out) == config
    assert ckpt["loop"]["episodes"] == 240
    # evaluate on A-H written as x_m,y_m reproduces the run's final errors
    csv = tmp_path / "targets.csv"
    csv.write_text("x_m,y_m\n" + "".join(f"{x!r},{y!r}\n" for x, y in metrics["targets_m"]))
    res = evaluate(out, csv, tmp_path / "r.json", figure=tmp_path / "fig6.png")
    assert res["final_error_mm"] == pytest.approx(metrics["final_error_mm"], rel=1e-5, abs=1e-4)
    assert json.loads((tmp_path / "r.json").read_text())["mean_error_mm"] == res["mean_error_mm"]
    assert (tmp_path / "fig6.png").stat().st_size > 1000
    # the same targets by angle and radius around the start
    csv2 = tmp_path / "angles.csv"
    csv2.write_text("angle_deg,radius_m\n" + "".join(f"{45 * k},0.14\n" for k in range(8)))
    res2 = evaluate(out, csv2, tmp_path / "r2.json")
    assert res2["final_error_mm"] == pytest.approx(metrics["final_error_mm"], rel=1e-3, abs=1e-2)


def test_existing_run_needs_resume(small_run):
    config, out, _ = small_run
    with pytest.raises(ValueError, match="exists"):
        _quiet(config, out)


def test_resume_with_another_config_raises(small_run):
    config, out, _ = small_run
    other = dataclasses.replace(config, seed=3)
    with pytest.raises(ValueError, match="seed"):
        _quiet(other, out, resume=True)


def test_corrupt_or_missing_checkpoint_raises(tmp_path):
    with pytest.raises(ValueError, match="no checkpoint"):
        load_checkpoint(tmp_path)
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt"):
        load_checkpoint(tmp_path)
    torch.save({"format": "something else"}, tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match="not a neuromotor training checkpoint"):
        _quiet(TrainingConfig(), tmp_path, resume=True)


def test_evaluate_rejects_a_bad_targets_file(small_run, tmp_path):
    _, out, _ = small_run
    csv = tmp_path / "bad.csv"
    csv.write_text("x,y\n0,0\n")
    with pytest.raises(ValueError, match="columns"):
        evaluate(out, csv, tmp_path / "r.json")


# ---------------------------------------------------------------------- resuming
@pytest.mark.parametrize(
    "learner, episodes, stop_after",
    [
        (TINY_NP, 72, 2),
        (SEQUENTIAL, 4, 2),
        pytest.param(BPTTConfig(lr=1e-3), 16, 1, marks=pytest.mark.slow),
    ],
)
def test_interrupted_and_resumed_run_ends_with_the_same_weights(
    tmp_path, learner, episodes, stop_after
):
    config = TrainingConfig(
        learner=learner,
        episodes=episodes,
        eval_every=32,
        seed=4,
        compile_plant=False,
        floor_iterations=0,
    )
    straight = _quiet(config, tmp_path / "a", figures=False)

    def interrupt(loop):
        if loop["updates"] == stop_after:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(TrainingInterrupted) as info:
        _quiet(config, tmp_path / "b", figures=False, callback=interrupt)
    assert info.value.signum == signal.SIGINT
    assert load_checkpoint(tmp_path / "b")[1]["loop"]["updates"] == stop_after
    resumed = _quiet(config, tmp_path / "b", resume=True, figures=False)
    a, b = load_checkpoint(tmp_path / "a")[1], load_checkpoint(tmp_path / "b")[1]
    for name in ("J_p", "B_p", "b_p"):
        assert torch.equal(a["network"][name], b["network"][name])
    assert resumed["loss_curve"] == straight["loss_curve"]
    assert resumed["final_error_mm"] == straight["final_error_mm"]
    if a["learner"].get("generator") is not None:
        assert torch.equal(a["learner"]["generator"], b["learner"]["generator"])
