"""The fastest-path defaults: which compiled plant each job gets, where compiled code is kept."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from neuromotor.generalization.experiment import search_gains_from_compiling
from neuromotor.learning.bptt import BPTTConfig
from neuromotor.learning.node_perturbation import (
    NodePerturbationConfig,
    PlainStep,
    RunningBaseline,
)
from neuromotor.plant import compile_cache
from neuromotor.plant.arm import fast_compile_options
from neuromotor.training import _rollout_batch


def test_rollout_batches_of_the_learners():
    assert _rollout_batch(NodePerturbationConfig.default(), 8) == 520  # 8 x 64 + 8 noise-free
    assert _rollout_batch(NodePerturbationConfig.paper(), 8) == 1
    running = NodePerturbationConfig(baseline=RunningBaseline(), step=PlainStep(), noise_draws=4)
    assert _rollout_batch(running, 8) == 32
    assert _rollout_batch(BPTTConfig(), 8) == 8
    assert _rollout_batch(BPTTConfig(repeats=3), 8) == 24


def test_fast_compile_options_per_batch():
    assert fast_compile_options(520) == {"chunk_steps": 1, "layout": "batch-last"}
    assert fast_compile_options(400)["layout"] == "batch-last"
    assert fast_compile_options(1)["layout"] == "batch-first"
    assert fast_compile_options(8, requires_grad=True) == {
        "chunk_steps": 1,
        "layout": "batch-first",
    }
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="batch_size must be a positive integer"):
            fast_compile_options(bad)


def test_generalize_compiles_only_large_searches():
    assert search_gains_from_compiling(40 * 10, 10)  # the paper's search
    assert not search_gains_from_compiling(8 * 10, 3)  # the quick reproduction's
    assert not search_gains_from_compiling(400, 1)  # one iteration: 400 rollouts


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("NEUROMOTOR_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.cache_dir() == tmp_path / "xdg" / "neuromotor" / "inductor"
    monkeypatch.setenv("NEUROMOTOR_CACHE_DIR", str(tmp_path / "mine"))
    assert compile_cache.cache_dir() == tmp_path / "mine" / "inductor"
    repo = Path(__file__).resolve().parents[1]
    assert repo not in compile_cache.cache_dir().parents


def test_persistent_cache_respects_a_users_inductor_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("NEUROMOTOR_CACHE_DIR", str(tmp_path / "mine"))
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "users"))
    assert compile_cache.use_persistent_cache() == str(tmp_path / "users")
    monkeypatch.delenv("TORCHINDUCTOR_CACHE_DIR")
    assert compile_cache.use_persistent_cache() == str(tmp_path / "mine" / "inductor")
    assert os.environ["TORCHINDUCTOR_CACHE_DIR"] == str(tmp_path / "mine" / "inductor")
    assert (tmp_path / "mine" / "inductor").is_dir()
