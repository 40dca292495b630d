"""Measures of a reach: straightness, speed profile against minimum jerk, submovements, endpoint.

These are the figures a motor neuroscientist reads off a reach (Morasso 1981; Flash and Hogan
1985). Each takes recorded hand kinematics, time-major as ``Trajectory`` holds them: positions
``(T + 1, batch, 2)`` in m and velocities ``(T + 1, batch, 2)`` in m/s at times ``(T + 1,)`` in s,
sample 0 the start. Everything is batched (no loop over reaches).

- **Linearity**: the largest perpendicular distance of the hand path from the straight line
  through the start and the target, over the whole execution, divided by the start-target
  distance. A straight reach scores 0, a semicircle 0.5.
- **Movement onset and end**: the speed threshold is ``threshold`` (5 %) of the reach's peak
  speed. The onset is where the speed first rises above it, the end where it last falls below it
  (after the end the speed stays below it until the end of the execution); both are
  interpolated linearly between samples. A hand still above the threshold at the end of the
  execution has not stopped: its end is the end of the execution (``stopped`` False).
  The movement time is ``end - onset``.
- **Speed-profile fit**: ``R^2 = 1 - SS_res / SS_tot`` over the samples between onset and end, of
  the measured speed against the minimum-jerk speed profile of the same distance and duration.
  The minimum-jerk reach of distance D and duration T has the speed
  ``v(t) = (D / T) 30 tau^2 (1 - tau)^2``, ``tau = t / T`` (the derivative of
  ``10 tau^3 - 15 tau^4 + 6 tau^5``); its own speed crosses the threshold at ``tau_f`` and
  ``1 - tau_f`` with ``16 tau_f^2 (1 - tau_f)^2 = threshold``. The reference is placed so that
  its crossings fall on the measured onset and end, and scaled so that it covers the distance
  the hand travelled between them (the integral of the measured speed). A minimum-jerk reach
  scores 1; the measure compares the shape and timing of the profile, the linearity its path.
- **Speed peaks**: local maxima of the speed that reach ``peak_height`` (10 %) of the peak speed
  and stand out by ``peak_prominence`` (5 % of the peak speed) from the deeper of the two
  valleys that separate them from a higher sample (or the ends of the reach): the prominence of
  ``scipy.signal.find_peaks``. A speed still rising at the end of the execution counts as a
  peak there (a submovement under way). One peak is one smooth movement; more are submovements.
- **Endpoint**: the final distance to the target (mm) and the final hand speed (m/s).
- **Peak speed** (m/s) and **movement time** (s), to compare with human data (about 0.5-1 m/s
  and 0.4-0.6 s for a 14 cm reach at a comfortable pace).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..units import MM

__all__ = [
    "SPEED_THRESHOLD",
    "PEAK_HEIGHT",
    "PEAK_PROMINENCE",
    "ReachMeasures",
    "minimum_jerk_fraction",
    "minimum_jerk_speed",
    "threshold_fraction",
    "linearity",
    "minimum_jerk_fit",
    "movement_window",
    "speed_profile_r2",
    "count_speed_peaks",
    "measure_reaches",
    "measure_trajectory",
    "reach_measures",
]

SPEED_THRESHOLD = 0.05
"""Onset and end of a movement: where the speed crosses this fraction of its peak."""
PEAK_HEIGHT = 0.10
"""A speed peak must reach this fraction of the peak speed."""
PEAK_PROMINENCE = 0.05
"""A speed peak must stand out by this fraction of the peak speed (its prominence)."""


def minimum_jerk_fraction(tau: torch.Tensor) -> torch.Tensor:
    """Fraction of the distance covered by a minimum-jerk reach: ``10 t^3 - 15 t^4 + 6 t^5``.

    Args:
        tau: normalized time t / T (any shape); clipped to [0, 1] (at rest before and after).
    """
    t = tau.clamp(0.0, 1.0)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t))


def minimum_jerk_speed(tau: torch.Tensor) -> torch.Tensor:
    """Normalized minimum-jerk speed ``30 t^2 (1 - t)^2`` (times D / T: m/s); 0 off [0, 1]."""
    inside = (tau >= 0) & (tau <= 1)
    return torch.where(inside, 30.0 * tau**2 * (1.0 - tau) ** 2, torch.zeros_like(tau))


def threshold_fraction(threshold: float = SPEED_THRESHOLD) -> float:
    """``tau_f`` in (0, 1/2): where a minimum-jerk speed crosses ``threshold`` of its peak.

    The peak is 1.875 D / T at tau = 1/2, so the normalized speed is ``16 t^2 (1 - t)^2`` and
    ``t (1 - t) = sqrt(threshold) / 4``.
    """
    _check_fraction("threshold", threshold)
    return 0.5 * (1.0 - math.sqrt(1.0 - math.sqrt(threshold)))


@dataclass(frozen=True)
class ReachMeasures:
    """The measures of a batch of reaches (each field (batch,), see the module docstring).

    Attributes:
        linearity: largest perpendicular deviation from the start-target line / its length.
        speed_profile_r2: R^2 of the speed against the minimum-jerk profile.
        speed_peaks: number of speed peaks (int64).
        final_error_mm: final distance to the target, mm.
        final_speed_mps: final hand speed, m/s.
        peak_speed_mps: largest hand speed, m/s.
        onset_s: movement onset, s from the start of the execution.
        end_s: movement end, s.
        movement_time_s: ``end_s - onset_s``.
        stopped: whether the speed was below the threshold at the end of the execution.
    """

    linearity: torch.Tensor
    speed_profile_r2: torch.Tensor
    speed_peaks: torch.Tensor
    final_error_mm: torch.Tensor
    final_speed_mps: torch.Tensor
    peak_speed_mps: torch.Tensor
    onset_s: torch.Tensor
    end_s: torch.Tensor
    movement_time_s: torch.Tensor
    stopped: torch.Tensor

    def per_reach(self) -> dict[str, list]:
        """Every field as a list (JSON-ready), one entry per reach."""
        return {k: v.tolist() for k, v in vars(self).items()}

    def summary(self) -> dict[str, float | int]:
        """Means over the batch (``mean_*``), the worst reaches and the single-peak count."""
        f = {k: v.double() for k, v in vars(self).items() if k not in ("speed_peaks", "stopped")}
        return {
            "mean_linearity": float(f["linearity"].mean()),
            "max_linearity": float(f["linearity"].max()),
            "mean_speed_profile_r2": float(f["speed_profile_r2"].mean()),
            "min_speed_profile_r2": float(f["speed_profile_r2"].min()),
            "single_peak_reaches": int((self.speed_peaks == 1).sum()),
            "reaches": int(self.speed_peaks.numel()),
            "mean_final_error_mm": float(f["final_error_mm"].mean()),
            "mean_final_speed_mps": float(f["final_speed_mps"].mean()),
            "max_final_speed_mps": float(f["final_speed_mps"].max()),
            "mean_peak_speed_mps": float(f["peak_speed_mps"].mean()),
            "mean_movement_time_s": float(f["movement_time_s"].mean()),
            "stopped_reaches": int(self.stopped.sum()),
        }

    def metrics(self) -> dict:
        """The keys every result file carries (``metrics.json``, ``evaluate``, ``generalize``).

        Per reach ``linearity``, ``speed_profile_r2``, ``speed_peaks``, ``peak_speed_mps``,
        ``movement_time_s``; their means ``mean_linearity``, ``mean_speed_profile_r2``; and
        ``reach_summary`` (``summary()``). The final error and speed are in every result file
        already.
        """
        keys = ("linearity", "speed_profile_r2", "speed_peaks", "peak_speed_mps", "movement_time_s")
        per = self.per_reach()
        s = self.summary()
        return {
            **{k: per[k] for k in keys},
            "mean_linearity": s["mean_linearity"],
            "mean_speed_profile_r2": s["mean_speed_profile_r2"],
            "reach_summary": s,
        }


# ---------------------------------------------------------------------------- the measures
def linearity(
    hand_pos: torch.Tensor, targets: torch.Tensor, start: torch.Tensor | None = None
) -> torch.Tensor:
    """Largest perpendicular distance from the start-target line over its length, (batch,).

    Args:
        hand_pos: (T + 1, batch, 2) hand path, m.
        targets: (batch, 2) targets, m.
        start: (batch, 2) or (2,) start of the reach, m (default: the first sample).
    """
    hand_pos = _check_series(hand_pos, "hand_pos", 2)
    targets = _check_points(targets, hand_pos.shape[1])
    start = hand_pos[0] if start is None else start.to(hand_pos).expand_as(targets)
    d = targets - start
    length = d.norm(dim=-1)
    if not bool((length > 0).all()):
        raise ValueError("linearity needs every target away from its start (distance > 0)")
    normal = torch.stack([-d[:, 1], d[:, 0]], -1) / length[:, None]
    dev = ((hand_pos - start) * normal).sum(-1).abs()  # (T + 1, batch)
    return dev.max(0).values / length


def movement_window(
    speed: torch.Tensor, time_s: torch.Tensor, threshold: float = SPEED_THRESHOLD
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Onset and end of each movement by the speed threshold (see the module docstring).

    Args:
        speed: (T + 1, batch) hand speed, m/s.
        time_s: (T + 1,) sample times, s, increasing.
        threshold: fraction of each reach's peak speed, in (0, 1).

    Returns:
        onset_s (batch,), end_s (batch,), stopped (batch,) bool.
    """
    _check_fraction("threshold", threshold)
    speed = _check_series(speed, "speed")
    time_s = _check_time(time_s, speed.shape[0])
    T1 = speed.shape[0]
    peak = speed.max(0).values
    if not bool((peak > 0).all()):
        raise ValueError("a reach whose hand never moves has no movement window (peak speed 0)")
    thr = threshold * peak
    above = speed > thr  # (T + 1, batch)
    idx = torch.arange(T1, device=speed.device)[:, None].expand_as(above)
    i_on = torch.where(above, idx, T1).min(0).values  # first sample above
    i_end = torch.where(above, idx, -1).max(0).values  # last sample above
    stopped = i_end < T1 - 1
    onset = _crossing(speed, time_s, thr, (i_on - 1).clamp(min=0), i_on)
    onset = torch.where(i_on == 0, time_s[0].expand_as(onset), onset)
    end = _crossing(speed, time_s, thr, i_end, (i_end + 1).clamp(max=T1 - 1))
    end = torch.where(stopped, end, time_s[-1].expand_as(end))
    return onset, end, stopped


def _crossing(speed, time_s, thr, i0, i1):
    """Time where the speed crosses thr between samples i0 and i1 (linear interpolation)."""
    b = torch.arange(speed.shape[1], device=speed.device)
    v0, v1 = speed[i0, b], speed[i1, b]
    t0, t1 = time_s[i0], time_s[i1]
    dv = v1 - v0
    w = torch.where(dv.abs() > 0, (thr - v0) / torch.where(dv == 0, 1.0, dv), 0.0).clamp(0, 1)
    return t0 + w * (t1 - t0)


def minimum_jerk_fit(
    speed: torch.Tensor, time_s: torch.Tensor, threshold: float = SPEED_THRESHOLD
) -> tuple[torch.Tensor, torch.Tensor]:
    """The minimum-jerk speed profile that ``speed_profile_r2`` compares each reach with.

    Args:
        speed: (T + 1, batch) hand speed, m/s.
        time_s: (T + 1,) sample times, s.
        threshold: onset/end threshold, fraction of the peak speed.

    Returns:
        reference: (T + 1, batch) the minimum-jerk speed whose threshold crossings fall on the
        measured onset and end and which covers the same distance between them, m/s (the whole
        minimum-jerk movement, from ``tau_f`` before the onset to ``tau_f`` after the end);
        inside: (T + 1, batch) bool, the samples between onset and end.
    """
    speed = _check_series(speed, "speed")
    time_s = _check_time(time_s, speed.shape[0]).to(speed)
    onset, end, _ = movement_window(speed, time_s, threshold)
    tau_f = threshold_fraction(threshold)
    duration = (end - onset) / (1.0 - 2.0 * tau_f)  # the full minimum-jerk movement
    t_start = onset - tau_f * duration
    inside = (time_s[:, None] >= onset) & (time_s[:, None] <= end)  # (T + 1, batch)
    if not bool((inside.sum(0) >= 3).all()):
        raise ValueError("a movement shorter than three samples has no speed profile to fit")
    unit = minimum_jerk_speed((time_s[:, None] - t_start) / duration.clamp_min(1e-12))
    covered = torch.where(inside, speed, 0.0).sum(0)
    scale = covered / torch.where(inside, unit, 0.0).sum(0).clamp_min(1e-30)
    return unit * scale, inside


def speed_profile_r2(
    speed: torch.Tensor, time_s: torch.Tensor, threshold: float = SPEED_THRESHOLD
) -> torch.Tensor:
    """R^2 of the speed between onset and end against the minimum-jerk profile, (batch,).

    Args:
        speed: (T + 1, batch) hand speed, m/s.
        time_s: (T + 1,) sample times, s.
        threshold: onset/end threshold, fraction of the peak speed.
    """
    ref, inside = minimum_jerk_fit(speed, time_s, threshold)
    n = inside.sum(0)
    mean = torch.where(inside, speed, 0.0).sum(0) / n
    ss_tot = torch.where(inside, (speed - mean) ** 2, 0.0).sum(0)
    ss_res = torch.where(inside, (speed - ref) ** 2, 0.0).sum(0)
    return 1.0 - ss_res / ss_tot.clamp_min(1e-30)


def count_speed_peaks(
    speed: torch.Tensor, height: float = PEAK_HEIGHT, prominence: float = PEAK_PROMINENCE
) -> torch.Tensor:
    """Number of speed peaks per reach (see the module docstring), (batch,) int64.

    Args:
        speed: (T + 1, batch) hand speed, m/s.
        height: a peak reaches this fraction of the reach's peak speed.
        prominence: a peak's prominence is at least this fraction of the peak speed.
    """
    _check_fraction("height", height)
    _check_fraction("prominence", prominence)
    speed = _check_series(speed, "speed")
    T1, B = speed.shape
    v = torch.cat([speed.new_zeros(1, B), speed, speed.new_zeros(1, B)]).T  # (B, T + 3), at rest
    peak = v.max(1).values
    mid = v[:, 1:-1]
    # a local maximum; the first sample of a plateau
    is_max = (mid > v[:, :-2]) & (mid >= v[:, 2:])
    out = torch.zeros(B, dtype=torch.int64, device=speed.device)
    for start in range(0, B, 64):  # chunks keep the (b, T, T) masks small
        sl = slice(start, start + 64)
        prom = _prominence(v[sl])  # (b, T + 3), at the interior samples
        ok = is_max[sl] & (mid[sl] >= height * peak[sl, None])
        ok = ok & (prom[:, 1:-1] >= prominence * peak[sl, None])
        out[sl] = ok.sum(1)
    return out


def _prominence(v: torch.Tensor) -> torch.Tensor:
    """scipy's prominence of every sample of v (b, L) taken as a peak (O(L^2) masks)."""
    L = v.shape[1]
    i = torch.arange(L, device=v.device)
    higher = v[:, None, :] > v[:, :, None]  # [b, i, j]: v_j > v_i
    left = higher & (i[None, None, :] < i[None, :, None])
    right = higher & (i[None, None, :] > i[None, :, None])
    jl = torch.where(left, i, -1).max(-1).values  # nearest higher sample on the left, or -1
    jr = torch.where(right, i, L).min(-1).values  # on the right, or L
    inf = torch.tensor(math.inf, dtype=v.dtype, device=v.device)
    in_left = (i[None, None, :] > jl[:, :, None]) & (i[None, None, :] <= i[None, :, None])
    in_right = (i[None, None, :] < jr[:, :, None]) & (i[None, None, :] >= i[None, :, None])
    vv = v[:, None, :].expand(-1, L, -1)
    base_l = torch.where(in_left, vv, inf).min(-1).values
    base_r = torch.where(in_right, vv, inf).min(-1).values
    return v - torch.maximum(base_l, base_r)


def measure_reaches(
    time_s: torch.Tensor,
    hand_pos: torch.Tensor,
    hand_vel: torch.Tensor,
    targets: torch.Tensor,
    start: torch.Tensor | None = None,
    *,
    threshold: float = SPEED_THRESHOLD,
    peak_height: float = PEAK_HEIGHT,
    peak_prominence: float = PEAK_PROMINENCE,
) -> ReachMeasures:
    """Every measure of a batch of recorded reaches.

    Args:
        time_s: (T + 1,) sample times, s.
        hand_pos: (T + 1, batch, 2) hand positions, m.
        hand_vel: (T + 1, batch, 2) hand velocities, m/s.
        targets: (batch, 2) targets, m.
        start: (batch, 2) or (2,) start of the reaches, m (default: the first sample).
        threshold: onset/end threshold (``SPEED_THRESHOLD``).
        peak_height: ``PEAK_HEIGHT``.
        peak_prominence: ``PEAK_PROMINENCE``.
    """
    hand_pos = _check_series(hand_pos, "hand_pos", 2)
    if not torch.is_tensor(hand_vel) or hand_vel.shape != hand_pos.shape:
        got = tuple(hand_vel.shape) if torch.is_tensor(hand_vel) else type(hand_vel).__name__
        raise ValueError(f"hand_vel must have hand_pos's shape {tuple(hand_pos.shape)}, got {got}")
    targets = _check_points(targets, hand_pos.shape[1]).to(hand_pos)
    speed = hand_vel.norm(dim=-1)
    time_s = _check_time(time_s, speed.shape[0]).to(speed)
    onset, end, stopped = movement_window(speed, time_s, threshold)
    return ReachMeasures(
        linearity=linearity(hand_pos, targets, start),
        speed_profile_r2=speed_profile_r2(speed, time_s, threshold),
        speed_peaks=count_speed_peaks(speed, peak_height, peak_prominence),
        final_error_mm=(hand_pos[-1] - targets).norm(dim=-1) / MM,
        final_speed_mps=speed[-1],
        peak_speed_mps=speed.max(0).values,
        onset_s=onset,
        end_s=end,
        movement_time_s=end - onset,
        stopped=stopped,
    )


def measure_trajectory(trajectory, targets: torch.Tensor, start=None, **kw) -> ReachMeasures:
    """``measure_reaches`` of an arm ``Trajectory`` (``Reacher.reach(x_e0).trajectory``)."""
    return measure_reaches(
        trajectory.time_s,
        trajectory.hand_position_m.detach(),
        trajectory.hand_velocity_mps.detach(),
        targets.detach(),
        start,
        **kw,
    )


def reach_measures(reacher, x_e0: torch.Tensor, targets: torch.Tensor, **kw) -> ReachMeasures:
    """Record the noise-free reaches of a ``rollout.Reacher`` from x_e0 (batch, N) and measure them.

    The start is the hand at S (``task.start_hand``); ``kw`` as for ``measure_reaches``.
    """
    with torch.no_grad():
        reach = reacher.reach(x_e0.detach())
    start = reacher.task.start_hand(dtype=targets.dtype, device=targets.device)
    return measure_trajectory(reach.trajectory, targets, start, **kw)


# ---------------------------------------------------------------------------- checks
def _check_fraction(name: str, v) -> None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0.0 < v < 1.0):
        raise ValueError(f"{name} must be a fraction in (0, 1), got {v!r}")


def _check_series(x, name: str, width: int | None = None) -> torch.Tensor:
    want = "(T + 1, batch)" if width is None else f"(T + 1, batch, {width})"
    ndim = 2 if width is None else 3
    if not torch.is_tensor(x) or x.ndim != ndim or (width is not None and x.shape[-1] != width):
        got = tuple(x.shape) if torch.is_tensor(x) else type(x).__name__
        raise ValueError(f"{name} must have shape {want}, got {got}")
    if x.shape[0] < 3 or x.shape[1] < 1:
        raise ValueError(f"{name} needs at least 3 samples and one reach, got {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contains non-finite values")
    return x


def _check_time(time_s, n: int) -> torch.Tensor:
    if not torch.is_tensor(time_s) or time_s.shape != (n,):
        got = tuple(time_s.shape) if torch.is_tensor(time_s) else type(time_s).__name__
        raise ValueError(f"time_s must have shape ({n},), got {got}")
    if not bool((time_s[1:] > time_s[:-1]).all()):
        raise ValueError("time_s must be strictly increasing")
    return time_s


def _check_points(targets, batch: int) -> torch.Tensor:
    if not torch.is_tensor(targets) or targets.shape != (batch, 2):
        got = tuple(targets.shape) if torch.is_tensor(targets) else type(targets).__name__
        raise ValueError(f"targets must have shape ({batch}, 2) in m, got {got}")
    return targets
