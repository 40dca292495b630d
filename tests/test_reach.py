"""Measures of a reach against analytic cases (minimum jerk, a semicircle, two bells) and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.signal import find_peaks, peak_prominences

from neuromotor.analysis.reach import (
    _prominence,
    count_speed_peaks,
    linearity,
    measure_reaches,
    minimum_jerk_fraction,
    minimum_jerk_speed,
    movement_window,
    speed_profile_r2,
    threshold_fraction,
)

F64 = torch.float64
START = torch.tensor([0.10, -0.20], dtype=F64)
D, T, T0 = 0.14, 0.4, 0.05  # distance m, duration s, onset s


def _time(n: int = 501, end: float = 0.5) -> torch.Tensor:
    return torch.linspace(0.0, end, n, dtype=F64)


def _min_jerk(angle: float, t: torch.Tensor = None):
    """A straight minimum-jerk reach of D m in T s from START at T0: (pos, vel, target)."""
    t = _time() if t is None else t
    u = torch.tensor([math.cos(angle), math.sin(angle)], dtype=F64)
    target = START + D * u
    tau = (t - T0) / T
    pos = START + minimum_jerk_fraction(tau)[:, None] * D * u
    vel = (minimum_jerk_speed(tau) * D / T)[:, None] * u
    return pos, vel, target


def test_minimum_jerk_profile_is_the_derivative_of_its_path():
    tau = torch.linspace(-0.2, 1.2, 1401, dtype=F64)
    f = minimum_jerk_fraction(tau)
    assert f[0] == 0 and f[-1] == 1 and float(minimum_jerk_fraction(torch.tensor(0.5))) == 0.5
    deriv = torch.gradient(f, spacing=(tau,))[0]
    assert torch.allclose(deriv[1:-1], minimum_jerk_speed(tau)[1:-1], atol=2e-4)
    assert float(minimum_jerk_speed(torch.tensor(0.5))) == pytest.approx(1.875)


def test_threshold_fraction_is_where_the_profile_crosses():
    for f in (0.02, 0.05, 0.2):
        tf = threshold_fraction(f)
        speed = minimum_jerk_speed(torch.tensor(tf, dtype=F64)) / 1.875
        assert float(speed) == pytest.approx(f, rel=1e-12)
    assert threshold_fraction(0.05) == pytest.approx(0.0594, abs=1e-4)


def test_straight_minimum_jerk_reach_scores_perfectly():
    reaches = [_min_jerk(a) for a in (0.0, 0.7, 2.5, -1.9)]
    pos = torch.stack([r[0] for r in reaches], 1)
    vel = torch.stack([r[1] for r in reaches], 1)
    targets = torch.stack([r[2] for r in reaches])
    m = measure_reaches(_time(), pos, vel, targets)
    assert float(m.linearity.max()) < 1e-12
    assert float(m.speed_profile_r2.min()) > 0.99999
    assert m.speed_peaks.tolist() == [1, 1, 1, 1]
    assert float(m.final_error_mm.max()) < 1e-9 and float(m.final_speed_mps.max()) < 1e-12
    assert torch.allclose(m.peak_speed_mps, torch.full((4,), 1.875 * D / T, dtype=F64))
    tf = threshold_fraction(0.05)
    assert torch.allclose(m.onset_s, torch.full((4,), T0 + tf * T, dtype=F64), atol=1e-5)
    assert torch.allclose(
        m.movement_time_s, torch.full((4,), (1 - 2 * tf) * T, dtype=F64), atol=2e-5
    )
    assert bool(m.stopped.all())


def test_r2_does_not_depend_on_sampling_or_scale():
    for n in (101, 251, 1001):
        pos, vel, target = _min_jerk(0.3, _time(n))
        speed = 3.0 * vel.norm(dim=-1)[:, None]  # any amplitude: the reference covers the distance
        assert float(speed_profile_r2(speed, _time(n))) > 0.9999


def test_semicircle_scores_half():
    t = _time(2001)
    phi = math.pi * minimum_jerk_fraction((t - T0) / T)
    target = START + torch.tensor([D, 0.0], dtype=F64)
    centre, r = (START + target) / 2, D / 2
    pos = centre + r * torch.stack([-torch.cos(phi), torch.sin(phi)], -1)
    assert torch.allclose(pos[0], START) and torch.allclose(pos[-1], target)
    assert float(linearity(pos[:, None], target[None])) == pytest.approx(0.5, abs=1e-6)


def test_linearity_is_perpendicular_deviation_over_length():
    target = START + torch.tensor([0.0, 0.2], dtype=F64)  # straight up, 20 cm
    path = torch.stack([START, START + torch.tensor([0.03, 0.1]), target])
    assert float(linearity(path[:, None], target[None])) == pytest.approx(0.15)
    # overshoot along the line is not a deviation
    path = torch.stack([START, START + torch.tensor([0.0, 0.3]), target])
    assert float(linearity(path[:, None], target[None])) == pytest.approx(0.0)


def test_two_superposed_bells_score_two_peaks():
    t = _time()
    bell = lambda c, w, a=1.0: a * torch.exp(-(((t - c) / w) ** 2))  # noqa: E731
    cases = {
        2: bell(0.15, 0.03) + bell(0.30, 0.03, 0.6),
        1: bell(0.2, 0.05),
        # a second bump under 10 % of the peak, and a shoulder without prominence: one peak
        -1: bell(0.2, 0.05) + bell(0.4, 0.02, 0.08),
        -2: bell(0.2, 0.05) + bell(0.27, 0.03, 0.3),
    }
    speed = torch.stack(list(cases.values()), 1)
    assert count_speed_peaks(speed).tolist() == [2, 1, 1, 1]


def test_speed_still_rising_at_the_end_counts_as_a_peak_and_not_stopped():
    t = _time()
    speed = torch.exp(-(((t - 0.15) / 0.03) ** 2)) + 5.0 * torch.clamp(t - 0.35, min=0)
    onset, end, stopped = movement_window(speed[:, None], t)
    assert not bool(stopped) and float(end) == pytest.approx(0.5)
    assert count_speed_peaks(speed[:, None]).tolist() == [2]


def test_prominence_equals_scipys():
    gen = np.random.default_rng(0)
    for _ in range(5):
        x = np.convolve(gen.standard_normal(300), np.ones(9) / 9, mode="same")
        x = x - x.min()
        peaks, _ = find_peaks(x)
        ours = _prominence(torch.tensor(x)[None])[0].numpy()
        np.testing.assert_allclose(ours[peaks], peak_prominences(x, peaks)[0], rtol=1e-12)


def test_peak_count_equals_scipys_find_peaks():
    gen = np.random.default_rng(1)
    x = np.abs(np.cumsum(gen.standard_normal((300, 6)), 0)) + 0.01
    x[-1] = 0.0  # ends falling: no end effect
    ours = count_speed_peaks(torch.tensor(x))
    for b in range(6):
        top = x[:, b].max()
        peaks, _ = find_peaks(np.r_[0, x[:, b], 0], height=0.1 * top, prominence=0.05 * top)
        assert int(ours[b]) == len(peaks)


def test_batched_equals_one_by_one():
    reaches = [_min_jerk(a) for a in (0.0, 1.0, 2.0)]
    t = _time()
    pos = torch.stack([r[0] for r in reaches], 1)
    vel = (
        torch.stack([r[1] for r in reaches], 1) * torch.tensor([1.0, 0.9, 1.1], dtype=F64)[:, None]
    )
    vel[:, 1] += 0.02 * torch.sin(60 * t)[:, None]  # a wobble
    targets = torch.stack([r[2] for r in reaches])
    batch = measure_reaches(t, pos, vel, targets).per_reach()
    for b in range(3):
        one = measure_reaches(t, pos[:, b : b + 1], vel[:, b : b + 1], targets[b : b + 1])
        for k, v in one.per_reach().items():
            assert v[0] == pytest.approx(batch[k][b], rel=1e-12, abs=1e-15)


def test_summary_counts_and_means():
    reaches = [_min_jerk(a) for a in (0.0, 1.0)]
    pos = torch.stack([r[0] for r in reaches], 1)
    vel = torch.stack([r[1] for r in reaches], 1)
    s = measure_reaches(_time(), pos, vel, torch.stack([r[2] for r in reaches])).summary()
    assert s["single_peak_reaches"] == 2 and s["reaches"] == 2 and s["stopped_reaches"] == 2
    assert s["mean_speed_profile_r2"] == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p, v, g: measure_reaches(_time(), p[:, :, :1], v, g), "hand_pos must have shape"),
        (lambda p, v, g: measure_reaches(_time(), p, v[:-1], g), "hand_vel must have"),
        (lambda p, v, g: measure_reaches(_time()[:-1], p, v, g), r"time_s must have shape"),
        (lambda p, v, g: measure_reaches(_time().flip(0), p, v, g), "strictly increasing"),
        (lambda p, v, g: measure_reaches(_time(), p, v, g[:, :1]), "targets must have shape"),
        (lambda p, v, g: measure_reaches(_time(), p * math.nan, v, g), "non-finite"),
        (lambda p, v, g: measure_reaches(_time(), p, 0 * v, g), "never moves"),
        (lambda p, v, g: measure_reaches(_time(), p, v, g, threshold=1.5), "threshold must be"),
        (lambda p, v, g: linearity(p, p[0]), "away from its start"),
    ],
)
def test_bad_input_is_named(call, match):
    pos, vel, target = _min_jerk(0.0)
    with pytest.raises(ValueError, match=match):
        call(pos[:, None], vel[:, None], target[None])
