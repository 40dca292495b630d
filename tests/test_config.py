"""Configuration as data: JSON round trips, dotted-key overrides and their errors, the CLI flags."""

from __future__ import annotations

import json
import math

import pytest

from neuromotor.cli import main
from neuromotor.config import decode, encode, override, parse_assignment
from neuromotor.learning.bptt import BPTTConfig
from neuromotor.learning.node_perturbation import AdamStep, NodePerturbationConfig, PlainStep
from neuromotor.task import CenterOutTask
from neuromotor.training import TrainingConfig
from neuromotor.units import DEG


def test_every_field_round_trips_through_json():
    c = override(
        TrainingConfig.make("bptt"),
        {"learner.max_grad_norm": 2.0, "task.radius_m": 0.1, "checkpoint_every": None},
    )
    assert decode(TrainingConfig, json.loads(json.dumps(encode(c)))) == c
    assert TrainingConfig.from_dict(c.to_dict()) == c


def test_missing_fields_take_their_defaults():
    d = TrainingConfig().to_dict()
    del d["task"], d["seed"]
    assert TrainingConfig.from_dict(d) == TrainingConfig()


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("a.b=1", "a.b", "1"),
        (" seed = 3 ", "seed", "3"),
        ("x=", "x", ""),
        ("t=[1,2]", "t", "[1,2]"),
    ],
)
def test_parse_assignment(text, key, value):
    assert parse_assignment(text) == (key, value)


@pytest.mark.parametrize("text", ["seed", "=3", ""])
def test_parse_assignment_refuses_malformed_text(text):
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_assignment(text)


def test_overrides_reach_nested_fields_with_their_types():
    c = override(
        TrainingConfig(),
        [
            "episodes=2e4",  # an integral float is an integer
            "learner.step.lr=3e-3",
            "learner.sigma_final=null",
            "task.start_posture_rad=0.8,1.5",
            "noise_in_drive=false",
            "stop_at_error_mm=1",
        ],
    )
    assert c.episodes == 20_000 and isinstance(c.episodes, int)
    assert c.learner.step.lr == 3e-3 and isinstance(c.learner.step, AdamStep)
    assert c.task.start_posture_rad == (0.8, 1.5)
    assert c.noise_in_drive is False
    assert c.stop_at_error_mm == 1.0 and isinstance(c.stop_at_error_mm, float)
    # the original is untouched
    assert TrainingConfig().episodes == 420_000


def test_a_class_name_chooses_a_configuration_type():
    c = override(TrainingConfig(), ["learner=BPTTConfig", "learner.lr=1e-3"])
    assert isinstance(c.learner, BPTTConfig) and c.learner.lr == 1e-3
    c = override(TrainingConfig(), ['learner.step={"type": "PlainStep", "eta": 0.05}'])
    assert c.learner.step == PlainStep(eta=0.05)
    c = override(TrainingConfig(), ["learner=NodePerturbationConfig"])
    assert c.learner == NodePerturbationConfig.default()


def test_explicit_targets_set_the_count():
    c = override(TrainingConfig(), ["task.targets_m=[[0.3, 0.2], [0.35, 0.25]]"])
    assert c.task.targets_m == ((0.3, 0.2), (0.35, 0.25)) and c.task.n_targets == 2


@pytest.mark.parametrize(
    "assignment, match",
    [
        ("learner.lrr=1", r"unknown key 'learner.lrr': NodePerturbationConfig has no field 'lrr'"),
        ("colour=blue", r"unknown key 'colour'.*allowed are"),
        ("seed.x=1", r"'seed' is 0, which has no fields"),
        ("episodes=abc", r"episodes: expected an integer, got 'abc'"),
        ("episodes=1.5", r"episodes: expected an integer"),
        ("episodes=0", r"episodes: episodes must be an integer >= 1, got 0"),
        ("noise_in_drive=1", r"noise_in_drive: expected true or false"),
        ("task.radius_m=-1", r"task.radius_m: radius_m must be positive"),
        ("task.start_posture_rad=[1]", r"task.start_posture_rad: expected 2 values"),
        ("task.targets_m=[[0.1]]", r"task.targets_m\[0\]: expected 2 values"),
        (
            "learner=Evolution",
            r"learner: expected one of \['BPTTConfig', 'NodePerturbationConfig', "
            r"'SubspaceConfig'\]",
        ),
        ("learner.step.lr=-1", r"learner.step.lr: lr must be a positive finite number"),
        ("network=three", r"network: network must be one of"),
        ("seed=null", r"seed: expected an integer, got None"),
        ("learner.sigma_final=abc", r"learner.sigma_final: expected a number"),
    ],
)
def test_bad_overrides_name_the_key(assignment, match):
    with pytest.raises(ValueError, match=match):
        override(TrainingConfig(), [assignment])


def test_unbound_task_is_a_specification():
    task = CenterOutTask(radius_m=0.1)
    assert not task.bound
    with pytest.raises(ValueError, match="unbound specification"):
        task.targets()
    from neuromotor.plant.kinematics import HandKinematics

    bound = task.bind(HandKinematics())
    assert bound.bound and bound == task  # the kinematics is not part of the configuration
    p_S = bound.start_hand(dtype=bound.kinematics.coef.dtype)
    d = (bound.targets(dtype=p_S.dtype) - p_S).norm(dim=-1)
    assert d.tolist() == pytest.approx([0.1] * 8, abs=1e-12)


def test_training_config_stores_the_task_unbound():
    from neuromotor.plant.kinematics import HandKinematics

    c = TrainingConfig(task=CenterOutTask(HandKinematics(), radius_m=0.12))
    assert not c.task.bound and c.task.radius_m == 0.12


# ---------------------------------------------------------------------------- the CLI
def _show(capsys, *args) -> dict:
    assert main(["train", "--show-config", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_show_config_prints_the_resolved_configuration(capsys):
    d = _show(
        capsys,
        "--method",
        "bptt",
        "--seed",
        "3",
        "--start-posture",
        "48",
        "88",
        "--set",
        "learner.max_grad_norm=1",
        "--set",
        "episodes=2000",
    )
    c = TrainingConfig.from_dict(d)
    assert isinstance(c.learner, BPTTConfig) and c.learner.max_grad_norm == 1.0
    assert c.seed == 3 and c.episodes == 2000
    assert c.task.start_posture_rad == pytest.approx((48 * DEG, 88 * DEG))


def test_config_file_then_overrides(tmp_path, capsys):
    f = tmp_path / "c.json"
    f.write_text(json.dumps(override(TrainingConfig.make("bptt"), {"seed": 7}).to_dict()))
    d = _show(capsys, "--config", str(f), "--set", "learner.lr=1e-4")
    assert d["seed"] == 7 and d["learner"]["lr"] == 1e-4 and d["learner"]["type"] == "BPTTConfig"


def test_targets_file_becomes_explicit_targets(tmp_path, capsys):
    f = tmp_path / "t.csv"
    f.write_text("angle_deg,radius_m\n0,0.05\n90,0.08\n")
    c = TrainingConfig.from_dict(_show(capsys, "--targets-file", str(f)))
    assert c.task.n_targets == 2
    (x0, y0), (x1, y1) = c.task.targets_m
    assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(math.hypot(0.05, 0.08), rel=1e-9)


@pytest.mark.parametrize(
    "args, match",
    [
        (["--set", "learner.foo=1"], "unknown key 'learner.foo'"),
        (["--set", "episodes"], "KEY=VALUE"),
        (["--start-posture", "45", "140"], "start posture .* outside the allowed joint ranges"),
        (["--set", "task.targets_m=[[0.9, 0.9]]"], "outside the reachable workspace"),
        (["--config", "missing.json"], "no such file"),
        (["--method", "bptt", "--config", "{cfg}"], "contradicts --config"),
    ],
)
def test_bad_training_configs_exit_2_before_any_work(tmp_path, capsys, args, match):
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps(TrainingConfig().to_dict()))
    args = [a.replace("{cfg}", str(cfg)) for a in args]
    out = tmp_path / "run"
    assert main(["train", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("neuromotor: error: ") and "Traceback" not in err
    assert __import__("re").search(match, err), err
    assert not out.exists()


def test_resume_refuses_new_settings(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--set", "episodes=5"]) == 2
    assert "drop --set" in capsys.readouterr().err


# ---------------------------------------------------------------------------- every field
def _leaf_keys(cls: type, prefix: str = "") -> set[tuple[str, str]]:
    """(dotted key, owning class) of every settable leaf below ``cls``'s annotated types."""
    import dataclasses
    import types
    import typing

    from neuromotor.config import _hints

    out = set()
    for f in dataclasses.fields(cls):
        if not f.metadata.get("config", True):
            continue
        key = prefix + f.name
        tp = _hints(cls)[f.name]
        members = (
            typing.get_args(tp)
            if typing.get_origin(tp) in (typing.Union, types.UnionType)
            else (tp,)
        )
        subs = [m for m in members if dataclasses.is_dataclass(m)]
        if not subs:
            out.add((key, cls.__name__))
        for m in subs:
            if dataclasses.fields(m):
                out |= _leaf_keys(m, key + ".")
    return out


def _candidates(value, key: str):
    """Values to try for a field whose current value is ``value`` (the first valid one wins)."""
    from neuromotor.learning.bptt import GRADIENTS, SCHEDULES
    from neuromotor.learning.subspace import BASES, ESTIMATORS
    from neuromotor.plant.kinematics import HandKinematics
    from neuromotor.training import NETWORKS

    if key.endswith("network"):
        return [n for n in NETWORKS if n != value]
    if key.endswith("schedule"):
        return [s for s in SCHEDULES if s != value]
    if key.endswith("gradient"):
        return [g for g in GRADIENTS if g != value]
    if key.endswith("basis"):
        return [b for b in BASES if b != value]
    if key.endswith("estimator"):
        return [e for e in ESTIMATORS if e != value]
    if key.endswith("targets_m"):
        return [CenterOutTask().bind(HandKinematics()).targets()[:3].tolist()]
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, int):
        return [value + 2, value + 1, 2 * value, 1]
    if isinstance(value, float):
        return [0.5 * value, 1.5 * value, value + 0.1, 0.98 * value]
    if isinstance(value, tuple | list):
        return [[v - 0.05 for v in value], [v + 0.05 for v in value]]
    if value is None:
        return [0.5, 2.0, 1e-4, 3, 20_000]
    raise AssertionError(f"no candidates for {key} = {value!r}")


def _get(config, key: str):
    obj = config
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def test_every_field_of_training_config_is_reachable_by_set(capsys):
    """Walk the dataclass tree: each leaf, in some learner context, is set by ``--set``.

    Each value goes through the ``--set`` text path (``KEY=JSON``) of ``override``, the task is
    bound as the CLI binds it, and one ``neuromotor train --show-config`` call per context sets
    every field that context reached at once.
    """
    from neuromotor.plant.kinematics import HandKinematics

    kinematics = HandKinematics()
    contexts = {
        "node perturbation": ["learner=NodePerturbationConfig"],
        "plain step": ["learner.step=PlainStep"],
        "the paper's rule": [
            'learner={"type": "NodePerturbationConfig", "sigma": 1.0, "sequential": true, '
            '"antithetic": false, "baseline": {"type": "RunningBaseline"}, '
            '"step": {"type": "PlainStep"}, "draws_by_error": false}'
        ],
        "bptt": ["learner=BPTTConfig"],
        "subspace": ["learner=SubspaceConfig"],
        "trajectory costs": ["task.trajectory=TrajectoryCost"],
    }
    wanted = _leaf_keys(TrainingConfig)
    reached = set()
    for base_sets in contexts.values():
        base = override(TrainingConfig(), base_sets)
        chosen = {}
        for key, owner in sorted(wanted - reached):
            try:
                current = _get(base, key)
            except AttributeError:
                continue  # a field of another choice (e.g. BPTTConfig's under a NP learner)
            if type(_get(base, key.rpartition(".")[0]) if "." in key else base).__name__ != owner:
                continue
            for value in [v for v in _candidates(current, key) if v != current]:
                try:
                    c = override(base, [f"{key}={json.dumps(value)}"])
                    if key.startswith("task."):
                        c.task.bind(kinematics)  # the workspace checks of the CLI
                except ValueError:
                    continue  # refused here (validation, workspace): try the next value
                got = _get(c, key)
                if isinstance(value, list):
                    value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
                assert got == (pytest.approx(value) if isinstance(value, float) else value), key
                assert got != current, key
                chosen[key] = value
                reached.add((key, owner))
                break
        # the command line, every chosen value of this context in one call (each alone is valid;
        # n_targets is left out where targets_m sets the count)
        sets = [a for s in base_sets for a in ("--set", s)]
        on_cli = [
            k
            for k in chosen
            if not (k == "task.n_targets" and "task.targets_m" in chosen)
            and not (k.startswith("learner.") and k.rpartition(".")[2] in _CONFLICTING)
        ]
        for key in on_cli:
            sets += ["--set", f"{key}={json.dumps(chosen[key])}"]
        resolved = TrainingConfig.from_dict(_show(capsys, *sets))
        for key in on_cli:
            want, got = chosen[key], _get(resolved, key)
            assert got == (pytest.approx(want) if isinstance(want, float) else want), key
    assert wanted - reached == set()
    assert len(wanted) > 60  # the tree was walked (TrainingConfig, learners, steps, task, inits)


_CONFLICTING = {"sequential", "antithetic", "draws_by_error", "self_coupling", "spectral_radius"}
"""Fields valid one at a time whose new values may conflict with each other in one call."""


def test_bptt_method_takes_the_tuned_learner_and_its_own_budget(capsys):
    from neuromotor.training import BPTT_EPISODES, BPTT_EVAL_EVERY

    d = _show(capsys, "--method", "bptt")
    c = TrainingConfig.from_dict(d)
    assert c.learner == BPTTConfig.default() != BPTTConfig.untuned()
    assert (c.episodes, c.eval_every) == (BPTT_EPISODES, BPTT_EVAL_EVERY)
    assert BPTT_EPISODES < TrainingConfig().episodes  # not node perturbation's 420 000
    # explicit settings win over the method's budget
    c = TrainingConfig.from_dict(_show(capsys, "--method", "bptt", "--episodes", "800"))
    assert c.episodes == 800 and c.eval_every == BPTT_EVAL_EVERY
    c = TrainingConfig.from_dict(_show(capsys, "--method", "bptt", "--set", "eval_every=8"))
    assert c.eval_every == 8
