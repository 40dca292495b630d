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
    # central differences: error h^2 max|v''| / 6 = 1e-6 * 60 / 6 = 1e-5 (measured 9.9e-6)
    assert torch.allclose(deriv[1:-1], minimum_jerk_speed(tau)[1:-1], rtol=0, atol=2e-5)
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
    assert float(m.linearity.max()) < 1e-15  # measured 2.0e-16
    # 1 - R^2 measured 1.2e-9: the linear interpolation of onset and end (3.0e-6 s off)
    assert float((1 - m.speed_profile_r2).abs().max()) < 5e-9
    assert m.speed_peaks.tolist() == [1, 1, 1, 1]
    assert float(m.final_error_mm.max()) < 1e-12 and float(m.final_speed_mps.max()) < 1e-15
    assert torch.allclose(m.peak_speed_mps, torch.full((4,), 1.875 * D / T, dtype=F64))
    tf = threshold_fraction(0.05)
    # measured 3.0e-6 s (onset) and 6.0e-6 s (movement time) at 1 ms sampling
    assert torch.allclose(m.onset_s, torch.full((4,), T0 + tf * T, dtype=F64), rtol=0, atol=1e-5)
    assert torch.allclose(
        m.movement_time_s, torch.full((4,), (1 - 2 * tf) * T, dtype=F64), rtol=0, atol=2e-5
    )
    assert bool(m.stopped.all())


@pytest.mark.parametrize(
    ("n", "bound"),  # 1 - R^2 measured 9.1e-7, 6.5e-9, 1.5e-10: the onset/end interpolation
    [(101, 3e-6), (251, 3e-8), (1001, 1e-9)],
)
def test_r2_does_not_depend_on_sampling_or_scale(n, bound):
    pos, vel, target = _min_jerk(0.3, _time(n))
    speed = 3.0 * vel.norm(dim=-1)[:, None]  # any amplitude: the reference covers the distance
    assert 0 <= 1 - float(speed_profile_r2(speed, _time(n))) < bound


def _bump(u: torch.Tensor) -> torch.Tensor:
    """sin^2 bump on tau in [0.15, 0.35], 0 elsewhere."""
    inside = (u > 0.15) & (u < 0.35)
    return torch.where(inside, torch.sin(math.pi * (u - 0.15) / 0.2) ** 2, 0.0)


@pytest.mark.parametrize("a", [0.2, 0.4])
def test_r2_of_a_distorted_profile_is_the_closed_form(a):
    """A minimum-jerk speed plus an antisymmetric pair of bumps away from the peak and the
    threshold crossings: onset, end, peak and distance are the minimum-jerk reach's, so the
    reference is the undistorted profile and R^2 = 1 - SS(bumps) / SS_tot, well below 1."""
    t = _time()
    tau = (t - T0) / T
    ref = minimum_jerk_speed(tau) * D / T
    speed = ref + a * (_bump(tau) - _bump(1 - tau)) * D / T
    tf = threshold_fraction(0.05)
    s, r, tn = speed.numpy(), ref.numpy(), t.numpy()
    inside = (tn >= T0 + tf * T) & (tn <= T0 + (1 - tf) * T)
    want = 1 - ((s - r)[inside] ** 2).sum() / ((s[inside] - s[inside].mean()) ** 2).sum()
    assert want < 0.99  # 0.981 and 0.927
    got = speed_profile_r2(speed[:, None], t)
    # measured 1.2e-9 and 1.1e-9 (the onset and end interpolated 3.0e-6 s off)
    assert abs(float(got) - want) < 5e-9
    vel = torch.stack([speed, 0 * speed], -1)[:, None]
    m = measure_reaches(t, ref.new_zeros(len(t), 1, 2), vel, START[None])
    assert float(m.speed_profile_r2) == float(got)


def test_a_reach_still_moving_at_its_end_reports_its_last_sample():
    """The execution ends at tau = 3/4 of a minimum-jerk reach: the final error and speed are
    the closed-form ones at the last sample, and the reach has not stopped."""
    end = T0 + 0.75 * T
    t = torch.linspace(0.0, end, 351, dtype=F64)
    pos, vel, target = _min_jerk(0.9, t)
    m = measure_reaches(t, pos[:, None], vel[:, None], target[None])
    f = 10 * 0.75**3 - 15 * 0.75**4 + 6 * 0.75**5
    assert float(m.final_error_mm) == pytest.approx(D * (1 - f) / 1e-3, rel=1e-12)
    assert float(m.final_speed_mps) == pytest.approx(30 * 0.75**2 * 0.25**2 * D / T, rel=1e-12)
    assert not bool(m.stopped) and float(m.end_s) == end
    assert float(m.movement_time_s) == pytest.approx(end - (T0 + threshold_fraction(0.05) * T),
                                                     abs=1e-5)  # fmt: skip


def test_semicircle_scores_half():
    t = _time(2001)
    phi = math.pi * minimum_jerk_fraction((t - T0) / T)
    target = START + torch.tensor([D, 0.0], dtype=F64)
    centre, r = (START + target) / 2, D / 2
    pos = centre + r * torch.stack([-torch.cos(phi), torch.sin(phi)], -1)
    assert torch.allclose(pos[0], START) and torch.allclose(pos[-1], target)
    # a sample sits at the top of the arc: measured exactly 0.5
    assert float(linearity(pos[:, None], target[None])) == pytest.approx(0.5, abs=1e-14)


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


def test_a_flat_top_is_one_peak_as_in_scipy():
    """Speeds clipped to plateaus of many equal samples: one peak per plateau (scipy too)."""
    t = _time()
    bell = lambda c, w: torch.exp(-(((t - c) / w) ** 2))  # noqa: E731
    speed = torch.stack(
        [bell(0.2, 0.05).clamp(max=0.7), (bell(0.15, 0.03) + bell(0.32, 0.03)).clamp(max=0.6)], 1
    )
    ours = count_speed_peaks(speed).tolist()
    for b in range(2):
        x = np.r_[0, speed[:, b].numpy(), 0]
        top = x.max()
        peaks, _ = find_peaks(x, height=0.1 * top, prominence=0.05 * top)
        assert ours[b] == len(peaks)
    assert ours == [1, 2]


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
    assert s["mean_speed_profile_r2"] == pytest.approx(1.0, abs=5e-9)  # measured 1.2e-9


def test_summary_is_the_means_and_extremes_of_the_per_reach_fields():
    """Reaches that differ in every field (truncated, distorted, two bells), so that a mean
    read as a max, or one field read for another, shows."""
    t = _time()
    tau = (t - T0) / T
    bell = lambda c, w, a: a * torch.exp(-(((t - c) / w) ** 2))  # noqa: E731
    speeds = torch.stack(
        [
            minimum_jerk_speed(tau) * D / T,
            (minimum_jerk_speed(tau) + 0.4 * (_bump(tau) - _bump(1 - tau))) * D / T,
            bell(0.15, 0.03, 0.5) + bell(0.30, 0.03, 0.3),
            bell(0.2, 0.05, 0.8) + 4.0 * torch.clamp(t - 0.42, min=0),  # still moving
        ],
        1,
    )
    angle = torch.tensor([0.3, 1.2, -2.0, 2.8], dtype=F64)
    u = torch.stack([angle.cos(), angle.sin()], -1)
    wobble = 0.01 * torch.sin(20 * t)[:, None, None] * torch.stack([-u[:, 1], u[:, 0]], -1)
    vel = speeds[..., None] * u + wobble
    dt = t[1] - t[0]
    pos = START + torch.cumsum(vel * dt, 0) - vel[:1] * dt
    targets = START + torch.tensor([0.14, 0.12, 0.10, 0.16], dtype=F64)[:, None] * u
    m = measure_reaches(t, pos, vel, targets)
    per, s = m.per_reach(), m.summary()
    f = {k: np.array(v, dtype=float) for k, v in per.items()}
    want = {
        "mean_linearity": f["linearity"].mean(),
        "max_linearity": f["linearity"].max(),
        "mean_speed_profile_r2": f["speed_profile_r2"].mean(),
        "min_speed_profile_r2": f["speed_profile_r2"].min(),
        "single_peak_reaches": int((f["speed_peaks"] == 1).sum()),
        "reaches": 4,
        "mean_final_error_mm": f["final_error_mm"].mean(),
        "mean_final_speed_mps": f["final_speed_mps"].mean(),
        "max_final_speed_mps": f["final_speed_mps"].max(),
        "mean_peak_speed_mps": f["peak_speed_mps"].mean(),
        "mean_movement_time_s": f["movement_time_s"].mean(),
        "stopped_reaches": int(f["stopped"].sum()),
    }
    assert set(s) == set(want)
    for k, v in want.items():
        assert s[k] == pytest.approx(v, rel=1e-12), k
    # the reaches differ where it matters: every mean differs from its extreme
    assert len(set(per["speed_peaks"])) > 1 and 0 < s["stopped_reaches"] < 4
    assert len(set(np.round(f["final_error_mm"], 6))) == 4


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
