"""Trajectory costs: optional terms added to the loss of eq. (32) for human-like reaches.

The paper scores a reach by its end alone, eq. (32): ``L = gamma1 ||p - p_d||^2 + gamma2
||p_dot||^2`` at the end of execution. Nothing asks the path in between to be straight or the
speed to be smooth, and the learned reaches curve and hook into the target (the paper names the
lack of trajectory constraints as a limitation, Sec. V). ``TrajectoryCost`` adds three weighted
terms, each in m^2 like eq. (32), so that the weights say how many square metres of final error
one unit of the term is worth:

``L = eq. (32) + w_track C_track + w_effort C_effort + w_jerk C_jerk``

- **Tracking** ``C_track = mean_k ||p(t_k) - p_ref(t_k)||^2`` (m^2): the squared distance of the
  hand from a minimum-jerk reference, averaged over the sample times ``t_k = k s dt``,
  ``k = 1..K`` (every ``sample_every_steps`` = s plant steps, the last one at the end of
  execution). The reference moves along the straight line from the start ``p_S`` to the target
  ``p_d`` with the minimum-jerk time course of Flash and Hogan (1985),
  ``p_ref(t) = p_S + (p_d - p_S) f((t - onset_s) / duration_s)``,
  ``f(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` on [0, 1] (0 before, 1 after): a straight path with a
  bell-shaped speed, at rest at the target from ``onset_s + duration_s`` on. ``w_track``
  (``tracking``) is dimensionless. Optionally the velocity too,
  ``C_vel = mean_k ||v(t_k) - v_ref(t_k)||^2`` (m^2/s^2) against the reference's velocity
  ``v_ref(t) = (p_d - p_S) f'(tau) / duration_s``, ``f'(tau) = 30 tau^2 (1 - tau)^2`` (zero
  before the onset and after the end: the hand should be at rest there), with the weight
  ``tracking_velocity_s2`` in s^2 (eq. (32) weighs the final velocity by gamma2 = 0.005 s^2).
- **Effort** ``C_effort = mean_t sum_i z_i(t)^2`` (dimensionless): the squared muscle
  excitations summed over the 9 muscles and averaged over the execution steps (every step, as
  the execution network computes them). ``w_effort`` (``effort_m2``) is in m^2.
- **Jerk** ``C_jerk = mean_k ||j(t_k)||^2`` (m^2/s^6), the hand jerk estimated at the interior
  sample times by the second difference of the hand velocity,
  ``j(t_k) = (v(t_{k+1}) - 2 v(t_k) + v(t_{k-1})) / h^2``, ``h = s dt``. ``w_jerk`` (``jerk_s6``)
  is in s^6.

Tracking and jerk are sums of squares of residuals (``residuals``), which is what the
Levenberg-Marquardt floor (``neuromotor.analysis.trajectory_floor``) optimizes; effort is added
as a scalar. The hand is sampled every ``s`` steps rather than at every step so that a rollout
keeps only ``T / s`` samples of the arm's state (``neuromotor.plant.sampled``); the terms are
then Riemann sums of the integrals over the execution.

``TrajectoryCost()`` is the human-like preset (``neuromotor train --task human-like``); the task
has no trajectory cost by default (``CenterOutTask(trajectory=None)``: eq. (32) alone, the
paper's loss).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .config import register

__all__ = ["TrajectoryCost", "minimum_jerk_reference", "minimum_jerk_reference_velocity"]


def _weight(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0.0 <= v < math.inf):
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(v)


def minimum_jerk_reference(
    time_s: torch.Tensor,
    start: torch.Tensor,
    targets: torch.Tensor,
    duration_s: float,
    onset_s: float = 0.0,
) -> torch.Tensor:
    """The minimum-jerk straight reach from ``start`` to ``targets``: (S, batch, 2), m.

    Args:
        time_s: (S,) times from the start of the execution, s.
        start: (2,) or (batch, 2) start, m.
        targets: (batch, 2) targets, m.
        duration_s: movement duration, s.
        onset_s: when the reference starts to move, s.
    """
    tau = ((time_s - onset_s) / duration_s).clamp(0.0, 1.0)
    frac = tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))  # 10 t^3 - 15 t^4 + 6 t^5
    return start + frac[:, None, None] * (targets - start)


def minimum_jerk_reference_velocity(
    time_s: torch.Tensor,
    start: torch.Tensor,
    targets: torch.Tensor,
    duration_s: float,
    onset_s: float = 0.0,
) -> torch.Tensor:
    """The velocity of ``minimum_jerk_reference``: (S, batch, 2), m/s (0 outside the movement)."""
    tau = (time_s - onset_s) / duration_s
    inside = (tau >= 0) & (tau <= 1)
    rate = torch.where(inside, 30.0 * tau**2 * (1.0 - tau) ** 2, torch.zeros_like(tau))
    return (rate / duration_s)[:, None, None] * (targets - start)


@register
@dataclass(frozen=True)
class TrajectoryCost:
    """Weighted trajectory terms added to eq. (32) (see the module docstring).

    The defaults are the human-like preset (``neuromotor train --task human-like``).

    Attributes:
        tracking: weight of the mean squared distance from the minimum-jerk reference,
            dimensionless (m^2 of loss per m^2 of mean squared deviation).
        duration_s: duration of the reference movement, s; with ``onset_s`` it must end within
            the execution (0.27 s).
        onset_s: when the reference starts to move, s after the start of the execution.
        tracking_velocity_s2: weight of the mean squared distance of the hand velocity from the
            reference's, s^2 (0: positions only).
        effort_m2: weight of the mean summed squared excitation, m^2.
        jerk_s6: weight of the mean squared hand jerk, s^6.
        sample_every_steps: plant steps between the hand samples of the tracking and jerk
            terms (10: every 10 ms).
    """

    tracking: float = 1.0
    duration_s: float = 0.2
    onset_s: float = 0.02
    tracking_velocity_s2: float = 0.0
    effort_m2: float = 0.0
    jerk_s6: float = 0.0
    sample_every_steps: int = 10

    def __post_init__(self) -> None:
        for name in ("tracking", "tracking_velocity_s2", "effort_m2", "jerk_s6", "onset_s"):
            object.__setattr__(self, name, _weight(name, getattr(self, name)))
        weights = (self.tracking, self.tracking_velocity_s2, self.effort_m2, self.jerk_s6)
        if not any(w > 0 for w in weights):
            raise ValueError(
                "a TrajectoryCost needs a positive weight (tracking, tracking_velocity_s2, "
                "effort_m2 or jerk_s6); use trajectory=None for eq. (32) alone"
            )
        d = self.duration_s
        if isinstance(d, bool) or not isinstance(d, int | float) or not (0 < d < math.inf):
            raise ValueError(f"duration_s must be positive and finite, got {d!r}")
        object.__setattr__(self, "duration_s", float(d))
        s = self.sample_every_steps
        if isinstance(s, bool) or not isinstance(s, int) or s < 1:
            raise ValueError(f"sample_every_steps must be a positive integer, got {s!r}")

    @classmethod
    def default(cls) -> TrajectoryCost:
        """The human-like preset (the field defaults)."""
        return cls()

    def check_execution(self, execution_s: float) -> None:
        """ValueError unless the reference movement ends within ``execution_s`` seconds."""
        end = self.onset_s + self.duration_s
        if end > execution_s + 1e-9:
            raise ValueError(
                f"the reference movement (onset_s {self.onset_s:g} + duration_s "
                f"{self.duration_s:g} = {end:g} s) must end within the execution "
                f"({execution_s:g} s)"
            )

    @property
    def has_residuals(self) -> bool:
        """Whether a term that needs hand samples (tracking, velocity, jerk) is weighted."""
        return self.tracking > 0 or self.tracking_velocity_s2 > 0 or self.jerk_s6 > 0

    def residuals(
        self,
        time_s: torch.Tensor,
        hand_pos: torch.Tensor,
        hand_vel: torch.Tensor,
        start: torch.Tensor,
        targets: torch.Tensor,
    ) -> torch.Tensor:
        """Residuals r (batch, R), m: ``sum r^2 = w_track C_track + w_vel C_vel + w_jerk C_jerk``.

        Args:
            time_s: (S,) sample times, s; sample 0 is the start of the execution.
            hand_pos: (S, batch, 2) hand positions at those times, m.
            hand_vel: (S, batch, 2) hand velocities, m/s.
            start: (2,) start of the reach p_S, m.
            targets: (batch, 2) targets p_d, m.

        Returns:
            ``[sqrt(w_track / K) (p - p_ref)]`` for samples 1..K, then
            ``[sqrt(w_vel / K) (v - v_ref)]`` for the same samples, then
            ``[sqrt(w_jerk / (K - 1)) j]`` for the interior samples, flattened per reach (terms
            of zero weight left out).
        """
        S, B = hand_pos.shape[:2]
        if S < 3:
            raise ValueError(f"trajectory costs need at least 3 hand samples, got {S}")
        parts = []
        if self.tracking > 0:
            ref = minimum_jerk_reference(time_s[1:], start, targets, self.duration_s, self.onset_s)
            w = math.sqrt(self.tracking / (S - 1))
            parts.append((w * (hand_pos[1:] - ref)).permute(1, 0, 2).reshape(B, -1))
        if self.tracking_velocity_s2 > 0:
            ref = minimum_jerk_reference_velocity(
                time_s[1:], start, targets, self.duration_s, self.onset_s
            )
            w = math.sqrt(self.tracking_velocity_s2 / (S - 1))
            parts.append((w * (hand_vel[1:] - ref)).permute(1, 0, 2).reshape(B, -1))
        if self.jerk_s6 > 0:
            h = time_s[1:] - time_s[:-1]  # (S - 1,); the last interval may be shorter
            acc = (hand_vel[1:] - hand_vel[:-1]) / h[:, None, None]  # at the mid-intervals
            mid = 0.5 * (h[1:] + h[:-1])
            jerk = (acc[1:] - acc[:-1]) / mid[:, None, None]  # at the interior samples
            w = math.sqrt(self.jerk_s6 / (S - 2))
            parts.append((w * jerk).permute(1, 0, 2).reshape(B, -1))
        if not parts:
            return hand_pos.new_zeros(B, 0)
        return torch.cat(parts, -1)

    def effort(self, z: torch.Tensor) -> torch.Tensor:
        """``w_effort C_effort`` (batch,), m^2, of excitations z (steps, batch, 9)."""
        if self.effort_m2 == 0:
            return z.new_zeros(z.shape[1])
        return self.effort_m2 * (z**2).sum(-1).mean(0)
