"""Tests of node perturbation: the eligibility sums, the estimate against autograd, baselines,
steps and configuration errors.

The gradient checks run a small network (N = 20, 20 preparation and 60 execution steps) through
the real plant and loss eq. (32) in float64.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from neuromotor.learning import (
    AdamStep,
    NodePerturbation,
    NodePerturbationConfig,
    NoiseFreeBaseline,
    PlainStep,
    RunningBaseline,
    eligibility,
)
from neuromotor.networks import ExecutionInit, ExecutionRNN, PreparationRNN
from neuromotor.plant.arm import Arm
from neuromotor.rollout import Reacher
from neuromotor.task import CenterOutTask

F64 = torch.float64
N, P, E = 20, 20, 60  # small network, short preparation and execution
# a fixed execution init that suits N = 20 (independent of ExecutionInit.default())
SMALL_EXEC = ExecutionInit(spectral_radius=0.99, b_e_bound=0.08, V_e_bound=0.4)


@pytest.fixture(scope="module")
def arm64() -> Arm:
    return Arm().double()


@pytest.fixture(scope="module")
def task64(arm64) -> CenterOutTask:
    return CenterOutTask(arm64.kinematics)


def _small(task, arm, seed: int, noise_in_drive: bool = True):
    prep = PreparationRNN(generator=seed, n_neurons=N, dtype=F64, noise_in_drive=noise_in_drive)
    exe = ExecutionRNN(SMALL_EXEC, generator=seed + 10, n_neurons=N, dtype=F64)
    return prep, Reacher(task, exe, arm, execution_steps=E)


def _flat(tensors) -> torch.Tensor:
    return torch.cat([t.detach().flatten() for t in tensors])


def _cos(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.dot(a / a.norm(), b / b.norm()))  # no eps clamp: updates are ~1e-10


# ---------------------------------------------------------------------- eligibility
def test_eligibility_equals_per_episode_outer_products():
    g = torch.Generator().manual_seed(0)
    T, B, n, M = 7, 5, 4, 2
    noise = torch.randn(T, B, n, generator=g, dtype=F64)
    x_p = torch.randn(T + 1, B, n, generator=g, dtype=F64)
    u = torch.randn(B, M, generator=g, dtype=F64)
    w = torch.randn(B, generator=g, dtype=F64)
    e = eligibility(noise, x_p, u, w)
    J = torch.zeros(n, n, dtype=F64)
    Bm = torch.zeros(n, M, dtype=F64)
    b = torch.zeros(n, dtype=F64)
    for k in range(B):
        for t in range(T):
            J += w[k] * torch.outer(noise[t, k], torch.tanh(x_p[t, k]))  # gamma_t r_{t-1}^T
            Bm += w[k] * torch.outer(noise[t, k], u[k])
            b += w[k] * noise[t, k]
    torch.testing.assert_close(e.J_p, J, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(e.B_p, Bm, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(e.b_p, b, rtol=1e-12, atol=1e-12)


def test_eligibility_rejects_mismatched_shapes():
    noise = torch.zeros(3, 2, 4)
    with pytest.raises(ValueError, match="x_p must have shape"):
        eligibility(noise, torch.zeros(3, 2, 4), torch.zeros(2, 2), torch.zeros(2))
    with pytest.raises(ValueError, match="weights"):
        eligibility(noise, torch.zeros(4, 2, 4), torch.zeros(2, 2), torch.zeros(3))


# ---------------------------------------------------------------------- the estimate
@pytest.mark.parametrize(
    "noise_in_drive, antithetic, draws, min_cos",
    [(True, True, 128, 0.5), (True, False, 128, 0.5), (False, True, 128, 0.5)],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_mean_update_points_along_autograd_gradient(
    task64, arm64, seed, noise_in_drive, antithetic, draws, min_cos
):
    prep, reacher = _small(task64, arm64, seed, noise_in_drive)
    targets = task64.targets(dtype=F64)[[0, 3]]
    x0 = prep.final_state(task64.input(targets), steps=P)
    loss = reacher.loss_from_initial_states(x0, targets).mean()
    grad = _flat(torch.autograd.grad(loss, [prep.J_p, prep.B_p, prep.b_p]))
    cfg = NodePerturbationConfig(
        sigma=0.01, step=PlainStep(eta=1e-3), noise_draws=draws, antithetic=antithetic
    )
    gen = torch.Generator().manual_seed(100 + seed)
    learner = NodePerturbation(cfg, prep, reacher, targets, gen, preparation_steps=P)
    before = _flat(learner.params)
    out = learner.step(0.0)
    assert out["episodes"] == 2 * draws + 2  # noisy + noise-free baseline rollouts
    delta = _flat(learner.params) - before
    assert _cos(delta, -grad) > min_cos


def test_error_scaled_noise_keeps_the_estimate_unbiased(task64, arm64):
    """Per-target sigma (0.01 and 0.002 here): the Adam gradient estimate still points along
    the exact gradient (the 1 / sigma_b^2 weights put every target on the same scale)."""
    prep, reacher = _small(task64, arm64, 2)
    targets = task64.targets(dtype=F64)[[1, 6]]
    x0 = prep.final_state(task64.input(targets), steps=P)
    loss = reacher.loss_from_initial_states(x0, targets).mean()
    grad = _flat(torch.autograd.grad(loss, [prep.J_p, prep.B_p, prep.b_p]))
    cfg = NodePerturbationConfig(
        sigma=0.01, noise_draws=128, step=AdamStep(lr=1e-3), sigma_reference_mm=10.0
    )
    learner = NodePerturbation(
        cfg, prep, reacher, targets, torch.Generator().manual_seed(5), preparation_steps=P
    )
    learner.last_error_mm = torch.tensor([10.0, 2.0], dtype=F64)
    torch.testing.assert_close(
        learner.target_sigmas(0.0), torch.tensor([0.01, 0.002], dtype=F64), rtol=1e-12, atol=0
    )
    learner.optimizer.step = lambda: None  # keep the estimate in .grad, weights unchanged
    learner.optimizer.zero_grad = lambda set_to_none=True: None
    learner.step(0.0)
    estimate = _flat([p.grad for p in learner.params])
    assert _cos(estimate, grad) > 0.5
    assert learner.last_error_mm.shape == (2,)  # updated from the noise-free rollouts


@pytest.mark.parametrize(
    "errors, want", [([20.0, 5.0, 1e-4], [0.1, 0.05, 1e-3]), ([10.0, 1.0, 0.5], [0.1, 0.01, 5e-3])]
)
def test_target_sigmas_scale_with_the_error(task64, arm64, errors, want):
    prep, reacher = _small(task64, arm64, 0)
    targets = task64.targets(dtype=F64)[:3]
    cfg = NodePerturbationConfig(sigma=0.1, sigma_reference_mm=10.0, sigma_min=1e-3)
    learner = NodePerturbation(cfg, prep, reacher, targets, torch.Generator(), preparation_steps=P)
    assert torch.equal(learner.target_sigmas(0.0), torch.full((3,), 0.1, dtype=F64))  # no errors
    learner.last_error_mm = torch.tensor(errors, dtype=F64)
    torch.testing.assert_close(
        learner.target_sigmas(0.0), torch.tensor(want, dtype=F64), rtol=1e-12, atol=0
    )


def test_adam_step_takes_the_sign_of_the_estimate(task64, arm64):
    """Adam's first step is -lr sign(g): its signs must equal the plain rule's on the same noise."""
    targets = task64.targets(dtype=F64)[[1, 5]]
    deltas = []
    for step in (PlainStep(eta=1.0), AdamStep(lr=1e-4, eps=1e-30)):
        prep, reacher = _small(task64, arm64, 3)
        cfg = NodePerturbationConfig(sigma=0.05, step=step, noise_draws=4)
        gen = torch.Generator().manual_seed(7)
        learner = NodePerturbation(cfg, prep, reacher, targets, gen, preparation_steps=P)
        before = _flat(learner.params)
        learner.step(0.0)
        deltas.append(_flat(learner.params) - before)
    plain, adam = deltas
    nz = plain != 0
    assert torch.equal(torch.sign(adam[nz]), torch.sign(plain[nz]))
    torch.testing.assert_close(adam[nz].abs(), torch.full_like(adam[nz], 1e-4), rtol=1e-6, atol=0)


# ---------------------------------------------------------------------- baselines and modes
def test_running_baseline_follows_eq14_and_skips_first_episode(task64, arm64):
    prep, reacher = _small(task64, arm64, 4)
    targets = task64.targets(dtype=F64)[[0, 2, 4]]
    a = 0.33
    cfg = NodePerturbationConfig(
        sigma=0.1, step=PlainStep(eta=1e-3), baseline=RunningBaseline(a), sequential=True
    )
    learner = NodePerturbation(
        cfg, prep, reacher, targets, torch.Generator().manual_seed(0), preparation_steps=P
    )
    before = _flat(learner.params)
    rewards = []
    for _ in range(3):  # one episode per target, targets in turn: no baseline yet, no update
        out = learner.step(0.0)
        assert out["episodes"] == 1
        rewards.append(-out["loss"])
    assert torch.equal(_flat(learner.params), before)
    torch.testing.assert_close(learner.R0, torch.tensor(rewards, dtype=F64), rtol=0, atol=0)
    out = learner.step(0.0)  # target 0 again: an update with R0 of its first episode
    assert not torch.equal(_flat(learner.params), before)
    expected = a * rewards[0] + (1 - a) * (-out["loss"])  # eq. (14)
    assert float(learner.R0[0]) == pytest.approx(expected, rel=1e-12)


def test_noise_free_baseline_reports_noise_free_losses(task64, arm64):
    prep, reacher = _small(task64, arm64, 5)
    targets = task64.targets(dtype=F64)[[0, 6]]
    cfg = NodePerturbationConfig(sigma=0.1, noise_draws=2, baseline=NoiseFreeBaseline())
    learner = NodePerturbation(
        cfg, prep, reacher, targets, torch.Generator().manual_seed(0), preparation_steps=P
    )
    with torch.no_grad():
        x0 = prep.final_state(task64.input(targets), steps=P)
        want = reacher.loss_from_initial_states(x0, targets)
    out = learner.step(0.0)
    torch.testing.assert_close(out["noise_free_loss"], want, rtol=1e-12, atol=0)


@pytest.mark.parametrize("max_norm", [1e-6, 1e-4])
def test_step_is_clipped(task64, arm64, max_norm):
    prep, reacher = _small(task64, arm64, 6)
    targets = task64.targets(dtype=F64)[[0, 4]]
    cfg = NodePerturbationConfig(
        sigma=0.5, step=AdamStep(lr=0.1), noise_draws=2, max_step_norm=max_norm
    )
    learner = NodePerturbation(
        cfg, prep, reacher, targets, torch.Generator().manual_seed(0), preparation_steps=P
    )
    before = _flat(learner.params)
    out = learner.step(0.0)
    norm = float((_flat(learner.params) - before).norm())
    assert norm == pytest.approx(max_norm, rel=1e-9)
    assert out["step_norm"] == pytest.approx(max_norm, rel=1e-9)


def test_sigma_schedule_is_geometric():
    cfg = NodePerturbationConfig(sigma=1.0, sigma_final=0.01)
    assert cfg.sigma_at(0.0) == 1.0
    assert cfg.sigma_at(0.5) == pytest.approx(0.1, rel=1e-12)
    assert cfg.sigma_at(1.0) == pytest.approx(0.01, rel=1e-12)
    assert NodePerturbationConfig(sigma=2.0).sigma_at(0.7) == 2.0


def test_state_dict_round_trip_continues_identically(task64, arm64):
    targets = task64.targets(dtype=F64)[[0, 4]]
    cfg = NodePerturbationConfig(sigma=0.1, step=AdamStep(lr=1e-3), noise_draws=2)

    def make():
        prep, reacher = _small(task64, arm64, 8)
        gen = torch.Generator().manual_seed(1)
        return prep, NodePerturbation(cfg, prep, reacher, targets, gen, preparation_steps=P)

    prep_a, a = make()
    a.step(0.0)
    state, weights = a.state_dict(), {k: v.clone() for k, v in prep_a.state_dict().items()}
    a.step(0.5)
    prep_b, b = make()
    prep_b.load_state_dict(weights)
    b.load_state_dict(state)
    b.step(0.5)
    for name in ("J_p", "B_p", "b_p"):
        assert torch.equal(getattr(prep_a, name), getattr(prep_b, name))


def _guarded(task, arm, ratio: float = 2.5):
    targets = task.targets(dtype=F64)[[0, 4]]
    cfg = NodePerturbationConfig(
        sigma=0.1, step=AdamStep(lr=1e-3, divergence_ratio=ratio), noise_draws=2
    )
    prep, reacher = _small(task, arm, 8)
    gen = torch.Generator().manual_seed(1)
    return prep, NodePerturbation(cfg, prep, reacher, targets, gen, preparation_steps=P)


def test_divergence_guard_returns_to_the_best_weights(task64, arm64):
    prep, learner = _guarded(task64, arm64)
    first = learner.step(0.0)
    assert first["reset"] is False and learner.best is not None
    best = [t.clone() for t in learner.best["params"]]
    assert torch.equal(learner.best["error_mm"], first["noise_free_error_mm"])
    assert not torch.equal(prep.b_p, best[2])  # the first update moved the weights
    # pretend the best weights were far better than the current ones (an untrained small network
    # barely moves the hand, so a real divergence is hard to provoke here)
    true_best = learner.best["error_mm"].clone()
    learner.best["error_mm"] = 1e-3 * true_best
    out = learner.step(0.1)
    assert float(out["noise_free_error_mm"].mean()) > 2.5 * float(learner.best["error_mm"].mean())
    assert out["reset"] is True and out["step_norm"] == 0.0 and learner.resets == 1
    for p, b in zip((prep.J_p, prep.B_p, prep.b_p), best, strict=True):
        assert torch.equal(p, b)
    assert learner.backoff_scale == 0.5 and not learner.optimizer.state
    assert torch.equal(learner.last_error_mm, learner.best["error_mm"])
    learner.best["error_mm"] = true_best
    again = learner.step(0.2)  # at the best weights: no reset, the multiplier recovers
    assert float(again["noise_free_error_mm"].mean()) == pytest.approx(float(true_best.mean()))
    assert again["reset"] is False
    assert learner.backoff_scale == pytest.approx(0.5 * 2 ** (1 / 50))


def test_divergence_guard_state_round_trip(task64, arm64):
    prep_a, a = _guarded(task64, arm64)
    a.step(0.0)
    true_best = a.best["error_mm"].clone()
    a.best["error_mm"] = 1e-3 * true_best  # as above: force a reset
    assert a.step(0.1)["reset"]
    a.best["error_mm"] = true_best
    state, weights = a.state_dict(), {k: v.clone() for k, v in prep_a.state_dict().items()}
    a.step(0.2)
    prep_b, b = _guarded(task64, arm64)
    prep_b.load_state_dict(weights)
    b.load_state_dict(state)
    assert b.resets == 1 and b.backoff_scale == 0.5
    b.step(0.2)
    for name in ("J_p", "B_p", "b_p"):
        assert torch.equal(getattr(prep_a, name), getattr(prep_b, name))
    assert a.backoff_scale == b.backoff_scale


# ---------------------------------------------------------------------- configuration errors
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": float("nan")}, "sigma"),
        ({"sigma_final": -1.0}, "sigma_final"),
        ({"noise_draws": 0}, "noise_draws"),
        ({"noise_draws": 2.5}, "noise_draws"),
        ({"antithetic": True, "noise_draws": 3}, "even"),
        ({"sequential": True}, "RunningBaseline"),
        ({"baseline": "running"}, "baseline"),
        ({"step": 0.1}, "step"),
        ({"max_step_norm": 0.0}, "max_step_norm"),
        ({"sigma_reference_mm": 10.0, "baseline": RunningBaseline()}, "NoiseFreeBaseline"),
        (
            {"step": AdamStep(error_reference_mm=3.0), "baseline": RunningBaseline()},
            "NoiseFreeBaseline",
        ),
        ({"draws_by_error": True, "antithetic": False}, "draws_by_error"),
        (
            {"step": AdamStep(divergence_ratio=2.0), "baseline": RunningBaseline()},
            "NoiseFreeBaseline",
        ),
        ({"sigma_reference_mm": -1.0}, "sigma_reference_mm"),
        ({"sigma_min": 0.0}, "sigma_min"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NodePerturbationConfig(**kwargs)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: RunningBaseline(alpha_trace=1.0), "alpha_trace"),
        (lambda: PlainStep(eta=-1.0), "eta"),
        (lambda: AdamStep(lr=0.0), "lr"),
        (lambda: AdamStep(beta1=1.0), "beta1"),
        (lambda: AdamStep(divergence_ratio=1.0), "divergence_ratio"),
        (lambda: AdamStep(divergence_ratio=float("inf")), "divergence_ratio"),
        (lambda: AdamStep(backoff=1.0), "backoff"),
        (lambda: AdamStep(recovery_updates=0), "recovery_updates"),
    ],
)
def test_bad_options_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_learner_rejects_bad_targets(task64, arm64):
    prep, reacher = _small(task64, arm64, 0)
    with pytest.raises(ValueError, match="targets"):
        NodePerturbation(
            NodePerturbationConfig(), prep, reacher, torch.zeros(3, 3), torch.Generator()
        )


@pytest.mark.parametrize("seed", [0, 1])
def test_estimate_is_the_gradient_and_leaves_the_weights(task64, arm64, seed):
    prep, reacher = _small(task64, arm64, seed)
    targets = task64.targets(dtype=F64)[[0, 3]]
    x0 = prep.final_state(task64.input(targets), steps=P)
    loss = reacher.loss_from_initial_states(x0, targets).mean()
    grad = _flat(torch.autograd.grad(loss, [prep.J_p, prep.B_p, prep.b_p]))
    cfg = NodePerturbationConfig(sigma=0.01, step=AdamStep(lr=1e-3), noise_draws=256)
    gen = torch.Generator().manual_seed(200 + seed)
    learner = NodePerturbation(cfg, prep, reacher, targets, gen, preparation_steps=P)
    before = _flat(learner.params)
    e, info = learner.estimate()
    assert torch.equal(_flat(learner.params), before)
    assert "step_norm" not in info and info["episodes"] == 2 * 256 + 2
    est = _flat([e.J_p, e.B_p, e.b_p])
    assert _cos(est, grad) > 0.5
    # unbiased: the projection on the exact gradient has the gradient's length
    assert float(torch.dot(est, grad) / torch.dot(grad, grad)) == pytest.approx(1.0, abs=0.25)


@pytest.mark.parametrize(
    "errors, want",
    [
        ([1.0, 1.0, 1.0, 1.0], [8, 8, 8, 8]),  # equal errors: equal shares
        ([10.0, 0.0, 0.0, 0.0], [26, 2, 2, 2]),  # one pair each, the rest to the one off target
        ([3.0, 1.0, 0.0, 0.0], [20, 8, 2, 2]),  # 12 pairs left: 9 and 3 more
    ],
)
def test_draws_by_error_share_the_batch(task64, arm64, errors, want):
    prep, reacher = _small(task64, arm64, 0)
    targets = task64.targets(dtype=F64)[:4]
    cfg = NodePerturbationConfig(sigma=0.01, noise_draws=8, draws_by_error=True)
    learner = NodePerturbation(
        cfg, prep, reacher, targets, torch.Generator().manual_seed(0), preparation_steps=P
    )
    assert learner.draw_counts() is None  # before the first update: equal draws
    learner.last_error_mm = torch.tensor(errors, dtype=F64)
    counts = learner.draw_counts()
    assert counts.tolist() == want and int(counts.sum()) == 4 * 8
    out = learner.step(0.0)
    assert out["episodes"] == 4 * 8 + 4


# ---------------------------------------------------------------------- the default step
def _targets_at_error(task, prep, reacher, error_mm: float) -> torch.Tensor:
    """Two targets that the noise-free reaches miss by ``error_mm`` (fixed-point iteration: the
    target is also the network's input)."""
    t = task.targets(dtype=F64)[[0, 4]]
    offset = torch.tensor([[1.0, 0.0], [0.0, 1.0]], dtype=F64) * error_mm * 1e-3
    with torch.no_grad():
        for _ in range(6):
            t = reacher.final_hand(prep.final_state(task.input(t), steps=P))[0] + offset
    return t


@pytest.mark.parametrize("error_mm, factor", [(1.5, 0.5), (12.0, 1.0), (0.01, 0.01)])
def test_default_step_is_scaled_by_the_error_and_slower_for_J_p(task64, arm64, error_mm, factor):
    """NodePerturbationConfig.default()'s step: Adam at 1e-2 (B_p, b_p) and 1e-3 (J_p) times
    clip(mean noise-free error / 3 mm, 0.01, 1). Adam's first step is -lr g / (|g| + eps)."""
    cfg = NodePerturbationConfig.default()
    assert cfg.step.lr == 1e-2 and cfg.step.J_p_lr_factor == 0.1
    assert cfg.step.error_reference_mm == 3.0 and cfg.step.min_factor == 0.01
    cfg = dataclasses.replace(cfg, noise_draws=8)  # fewer draws: the step rule is the same
    deltas, estimates = [], []
    targets = _targets_at_error(task64, *_small(task64, arm64, 9), error_mm)
    for use_estimate in (False, True):
        prep, reacher = _small(task64, arm64, 9)  # the same network twice
        learner = NodePerturbation(
            cfg, prep, reacher, targets, torch.Generator().manual_seed(3), preparation_steps=P
        )
        before = [p.detach().clone() for p in learner.params]
        if use_estimate:  # the same batch (same generator state), weights left alone
            e, info = learner.estimate(0.0)
            estimates = [e.J_p, e.B_p, e.b_p]
        else:
            info = learner.step(0.0)
            deltas = [p.detach() - b for p, b in zip(learner.params, before, strict=True)]
        err = float(info["noise_free_error_mm"].mean())
    assert err == pytest.approx(error_mm, rel=0.02)
    lr = 1e-2 * min(max(err / 3.0, 0.01), 1.0)
    assert lr == pytest.approx(1e-2 * factor, rel=0.02)
    eps = cfg.step.eps
    for delta, g, scale in zip(deltas, estimates, (0.1, 1.0, 1.0), strict=True):
        expected = -lr * scale * g / (g.abs() + eps)
        torch.testing.assert_close(delta, expected, rtol=1e-6, atol=1e-12)
        assert (delta.abs() > 0.9 * lr * scale).float().mean() > 0.5  # most move by ~the step


def test_paper_rule_is_one_plain_update_per_episode(task64, arm64):
    """NodePerturbationConfig.paper(): targets in turn, R0 from eq. (14) before the episode, and
    dW = eta (R - R0) e (eqs. 13, 15-17), recomputed here from the same noise draws."""
    eta, sigma = 0.5, 0.05
    cfg = NodePerturbationConfig.paper(eta=eta, sigma=sigma)
    assert cfg.sequential and isinstance(cfg.baseline, RunningBaseline)
    assert cfg.baseline.alpha_trace == 0.33 and cfg.step == PlainStep(eta=eta)
    prep, reacher = _small(task64, arm64, 10)
    targets = task64.targets(dtype=F64)[[2, 6]]
    learner = NodePerturbation(
        cfg, prep, reacher, targets, torch.Generator().manual_seed(4), preparation_steps=P
    )
    assert learner.episodes_per_update == 1
    draws = torch.Generator().manual_seed(4)  # the learner's draws, replayed

    def episode(k):
        noise = torch.randn((P, 1, N), generator=draws, dtype=F64) * sigma
        u = task64.input(targets[k : k + 1])
        with torch.no_grad():
            x_p = prep(u, noise)
            p, v = reacher.final_hand(x_p[-1])
            return -task64.loss(p, v, targets[k : k + 1]), noise, x_p, u

    rewards = []
    for k in (0, 1):  # first episode of each target: R0 is set, no update
        before = [p.detach().clone() for p in learner.params]
        out = learner.step(0.0)
        R, *_ = episode(k)
        rewards.append(R)
        assert out["episodes"] == 1 and -out["loss"] == pytest.approx(float(R), rel=1e-12)
        assert all(torch.equal(p, b) for p, b in zip(learner.params, before, strict=True))
    before = [p.detach().clone() for p in learner.params]
    R, noise, x_p, u = episode(0)
    learner.step(0.0)  # target 0 again
    e = eligibility(noise, x_p, u, R - rewards[0])
    for p, b, name in zip(learner.params, before, ("J_p", "B_p", "b_p"), strict=True):
        torch.testing.assert_close(p.detach() - b, eta * getattr(e, name), rtol=1e-9, atol=1e-15)
    assert float(learner.R0[0]) == pytest.approx(float(0.33 * rewards[0] + 0.67 * R), rel=1e-12)
    assert float(learner.R0[1]) == float(rewards[1])
