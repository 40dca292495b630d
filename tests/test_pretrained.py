"""The trained run shipped with the package: loadable, and its recorded errors still hold."""

from __future__ import annotations

import json

import pytest

from neuromotor.pretrained import run_dir, slim_checkpoint
from neuromotor.training import METRICS, load_checkpoint, load_trained, noise_free_evaluation, train


def test_shipped_run_reproduces_its_recorded_errors():
    """A change to the plant, the networks' initialization or the task moves these numbers."""
    metrics = json.loads((run_dir() / METRICS).read_text())
    config, setup, ckpt = load_trained(run_dir())
    assert config.seed == metrics["seed"] and ckpt["loop"]["episodes"] == metrics["episodes"]
    ev = noise_free_evaluation(setup)
    assert ev["final_error_mm"] == pytest.approx(metrics["final_error_mm"], rel=1e-3, abs=2e-3)


def test_slim_checkpoint_cannot_be_resumed(tmp_path):
    config, _ = load_checkpoint(run_dir())
    slim_checkpoint(run_dir(), tmp_path / "copy")
    _, ckpt = load_checkpoint(tmp_path / "copy")
    assert ckpt["learner"] is None and "eval_curve" not in ckpt["loop"]
    with pytest.raises(ValueError, match="weights only"):
        train(config, tmp_path / "copy", resume=True, progress=False)
