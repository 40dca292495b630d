"""External forces on the arm: a velocity-dependent force field and step loads.

A force field at the hand (Shadmehr & Mussa-Ivaldi 1994, J. Neurosci. 14(5):3208-3224: a robot
pushes on the hand with ``F = B v``, a force proportional to the hand velocity) and loads that
switch on at a given time (a constant force at the hand, a constant torque at the joints). The
hand force enters the joints as ``tau = J(q)^T F`` (``dynamics.joint_torque_of_hand_force``).

Both are held over a control step at their value at its start, like the action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["ViscousField", "StepLoad"]


def _matrix(B) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        t = torch.as_tensor(B, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"B_Nspm must be a 2x2 matrix (N s/m) of numbers, got {B!r}") from None
    if t.shape != (2, 2):
        raise ValueError(f"B_Nspm must be a 2x2 matrix (N s/m), got shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"B_Nspm must be finite, got {t.tolist()}")
    return tuple(tuple(row) for row in t.tolist())


@dataclass(frozen=True)
class ViscousField:
    """A velocity-dependent force field at the hand, ``F = B v`` (task frame, N).

    Attributes:
        B_Nspm: the 2x2 viscosity matrix, N s/m. A curl field is a rotation of the velocity by
            90 degrees, ``B = b [[0, 1], [-1, 0]]`` (``ViscousField.curl``): it pushes
            perpendicular to the movement and does no work on the hand.
    """

    B_Nspm: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 15.0), (-15.0, 0.0))

    def __post_init__(self) -> None:
        object.__setattr__(self, "B_Nspm", _matrix(self.B_Nspm))

    @classmethod
    def curl(cls, b_Nspm: float = 15.0, clockwise: bool = True) -> ViscousField:
        """A curl field of strength ``b_Nspm`` (N s/m): ``F = b (v_y, -v_x)`` when clockwise."""
        if not (math.isfinite(b_Nspm) and b_Nspm >= 0):
            raise ValueError(f"b_Nspm must be finite and >= 0, got {b_Nspm!r}")
        s = 1.0 if clockwise else -1.0
        return cls(((0.0, s * b_Nspm), (-s * b_Nspm, 0.0)))

    def matrix(self, like: torch.Tensor) -> torch.Tensor:
        """B as a (2, 2) tensor of ``like``'s dtype and device, N s/m."""
        return torch.tensor(self.B_Nspm, dtype=like.dtype, device=like.device)

    def force(self, hand_velocity: torch.Tensor) -> torch.Tensor:
        """``F = B v``: (batch, 2) N for hand velocities (batch, 2), m/s."""
        if not torch.is_tensor(hand_velocity) or hand_velocity.shape[-1:] != (2,):
            got = (
                tuple(hand_velocity.shape)
                if torch.is_tensor(hand_velocity)
                else type(hand_velocity)
            )
            raise ValueError(f"hand_velocity must have shape (batch, 2), got {got}")
        return hand_velocity @ self.matrix(hand_velocity).T


@dataclass(frozen=True)
class StepLoad:
    """A load that switches on at ``onset_s`` and stays on for ``duration_s``.

    Attributes:
        hand_force_N: force at the hand (x, y) in the task frame, N.
        joint_torque_Nm: torque at (shoulder, elbow), N m.
        onset_s: when the load switches on, s from the episode's start.
        duration_s: how long it stays on, s (inf: to the end).
    """

    hand_force_N: tuple[float, float] = (0.0, 0.0)
    joint_torque_Nm: tuple[float, float] = (0.0, 0.0)
    onset_s: float = 0.2
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        for name in ("hand_force_N", "joint_torque_Nm"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 2 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be two finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if not (math.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ValueError(f"onset_s must be finite and >= 0, got {self.onset_s!r}")
        if not (self.duration_s > 0):
            raise ValueError(f"duration_s must be > 0 (inf: to the end), got {self.duration_s!r}")

    def active(self, t_s: float) -> bool:
        """Whether the load is on at time ``t_s``."""
        return self.onset_s <= t_s < self.onset_s + self.duration_s
