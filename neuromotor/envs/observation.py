"""What a controller senses: delayed, noisy proprioception and vision.

The observation of an env at control step k is

    o_k = [task inputs_k, vision(t_{k - d_v}) + n_v, proprioception(t_{k - d_p}) + n_p],

with the delays ``d = delay_s / dt`` whole control steps and ``n`` independent Gaussian noise
drawn at each step. Before the episode's start the arm is taken to have rested where it starts,
so a delayed signal shows the start state until the delay has passed.

Proprioception is a choice of object: :class:`MuscleProprioception` (musculotendon lengths and
velocities, the spindles' inputs; MotorNet's default senses fibre lengths and velocities in the
same normalization) or :class:`JointProprioception` (joint angles and velocities). Vision is the
hand position in the task frame, m.

The default delays, 20 ms proprioceptive and 70 ms visual, are round figures of the order of the
fastest (spinal, short-latency) proprioceptive loop and of visuomotor corrections; they are
settings, not measurements of this arm (docs/envs.md says what they rest on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

__all__ = [
    "MuscleProprioception",
    "JointProprioception",
    "ObservationModel",
    "DelayLine",
    "delay_steps",
]


@dataclass(frozen=True)
class MuscleProprioception:
    """Musculotendon lengths and velocities of the 9 muscles, normalized.

    ``(L_MT - l_slack) / l_opt`` (1 where a rigid-tendon fibre sits at its optimal length along
    the tendon) and ``v_MT / (V_max l_opt)`` (fraction of the maximum shortening velocity).
    """

    size: int = field(default=18, init=False)

    def sense(self, arm, q, qd, batch_last: bool = False, geometry: tuple | None = None):
        """(batch, 18) lengths then velocities at joint angles ``q`` (batch, 2), rad, and
        velocities ``qd`` (batch, 2), rad/s; with ``batch_last`` (18, batch) from (2, batch).
        ``geometry``: ``arm.geometry._lengths_and_gradient(q)`` if already computed."""
        if geometry is None:
            geometry = arm.geometry._lengths_and_gradient(q, batch_last)
        L, dL1, dL2 = geometry
        if batch_last:
            v = dL1 * qd[:1] + dL2 * qd[1:]  # eq. (4): v_MT = -R qd
        else:
            v = dL1 * qd[:, :1] + dL2 * qd[:, 1:]
        k = arm.muscles.constants(q, batch_last)
        length = (L - k.tendon_slack_length_m) / k.optimal_fiber_length_m
        return torch.cat([length, v / k.max_fiber_velocity_mps], 0 if batch_last else -1)


@dataclass(frozen=True)
class JointProprioception:
    """Joint angles (rad) and joint velocities (rad/s), shoulder then elbow."""

    size: int = field(default=4, init=False)

    def sense(self, arm, q, qd, batch_last: bool = False, geometry: tuple | None = None):
        """(batch, 4): ``(q, qd)`` ((4, batch) with ``batch_last``); ``geometry`` unused."""
        return torch.cat([q, qd], 0 if batch_last else -1)


_PROPRIOCEPTION = (MuscleProprioception, JointProprioception)


@dataclass(frozen=True)
class ObservationModel:
    """Delays and noise of the sensory feedback.

    Attributes:
        proprioception: :class:`MuscleProprioception` or :class:`JointProprioception`.
        proprioception_delay_s: delay of proprioception, s (20 ms); a whole number of control
            steps, at least one.
        vision_delay_s: delay of vision (hand position), s (70 ms); the same rule.
        proprioception_noise: standard deviation of the Gaussian noise on each proprioceptive
            entry, in its (normalized) units (0.001).
        vision_noise_m: standard deviation of the noise on each hand coordinate, m (0.001).
    """

    proprioception: MuscleProprioception | JointProprioception = field(
        default_factory=MuscleProprioception
    )
    proprioception_delay_s: float = 0.02
    vision_delay_s: float = 0.07
    proprioception_noise: float = 0.001
    vision_noise_m: float = 0.001

    def __post_init__(self) -> None:
        if not isinstance(self.proprioception, _PROPRIOCEPTION):
            raise ValueError(
                "proprioception must be MuscleProprioception() or JointProprioception(), got "
                f"{self.proprioception!r}"
            )
        for name in ("proprioception_delay_s", "vision_delay_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v!r}")
        for name in ("proprioception_noise", "vision_noise_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite standard deviation >= 0, got {v!r}")

    @property
    def size(self) -> int:
        """Entries of the sensory part of the observation: 2 (vision) + proprioception."""
        return 2 + self.proprioception.size


def delay_steps(delay_s: float, dt: float, name: str) -> int:
    """The delay in whole control steps of ``dt`` s; ValueError if shorter than one step or not
    a whole number of steps (to 1e-9 of a step)."""
    d = delay_s / dt
    if d < 1 - 1e-9:
        raise ValueError(
            f"{name} = {delay_s!r} s is shorter than the control step dt = {dt!r} s; allowed are "
            f"whole multiples of dt, at least dt"
        )
    if abs(d - round(d)) > 1e-9:
        raise ValueError(
            f"{name} = {delay_s!r} s is not a whole number of control steps dt = {dt!r} s "
            f"({d:.4g} steps); allowed are whole multiples of dt"
        )
    return int(round(d))


class DelayLine:
    """A batched delay of ``d`` steps: ``push(x_k)`` returns ``x_{k-d}``.

    The line holds references to the last ``d`` pushed tensors (no copies, so gradients flow
    through the delayed values); ``fill(x)`` starts it as if ``x`` had been pushed forever.
    """

    def __init__(self, d: int) -> None:
        if int(d) != d or d < 1:
            raise ValueError(f"a delay line needs d >= 1 steps, got {d!r}")
        self.d = int(d)
        self._buf: list[torch.Tensor] = []
        self._head = 0

    def fill(self, x: torch.Tensor) -> torch.Tensor:
        """Start the line at ``x`` (returned, the value seen now)."""
        self._buf = [x] * self.d
        self._head = 0
        return x

    def push(self, x: torch.Tensor) -> torch.Tensor:
        """Insert ``x_k`` and return ``x_{k-d}``."""
        out = self._buf[self._head]
        self._buf[self._head] = x
        self._head = (self._head + 1) % self.d
        return out
