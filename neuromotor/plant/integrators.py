"""Fixed-step integrators, as objects passed to the arm.

An integrator advances a state by one step ``dt`` given a vector field ``f(state) -> (derivative,
observation)``. States and derivatives are dataclasses with the same fields that support
``state.axpy(derivative, h)`` (``state + h * derivative`` field by field) and
``state.replace(**fields)``; a second-order pair is exposed as ``state.q`` / ``state.qd``.

The observation returned by ``f`` at the start of the step is passed through, so a rollout can
record tendon forces and other outputs without evaluating the model twice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import torch

__all__ = ["Integrator", "SemiImplicitEuler", "ExplicitEuler", "RK4"]

S = TypeVar("S")


class Integrator(Protocol):
    """What the arm needs from an integrator."""

    order: int

    def step(self, f, state: S, dt: float) -> tuple[S, Any]:
        """Advance ``state`` by ``dt``; return the new state and ``f``'s observation at it."""
        ...


@dataclass(frozen=True)
class SemiImplicitEuler:
    """Semi-implicit (symplectic) Euler: velocities first, then positions with the new velocities.

    ``qd_{n+1} = qd_n + dt qdd(x_n)``, ``q_{n+1} = q_n + dt qd_{n+1}``; every other state field
    (activation, fibre length) takes an explicit Euler step. First order, one model evaluation per
    step, and far better energy behaviour than explicit Euler for the mechanical part.
    """

    order: int = 1

    def step(self, f, state, dt: float):
        d, obs = f(state)
        nxt = state.axpy(d, dt)  # explicit Euler on every field ...
        return nxt.replace(q=torch.add(state.q, nxt.qd, alpha=dt)), obs  # ... q from the new qd


@dataclass(frozen=True)
class ExplicitEuler:
    """Forward Euler on every field. First order; mostly useful as a reference in tests."""

    order: int = 1

    def step(self, f, state, dt: float):
        d, obs = f(state)
        return state.axpy(d, dt), obs


@dataclass(frozen=True)
class RK4:
    """The classical fourth-order Runge-Kutta method (four model evaluations per step)."""

    order: int = 4

    def step(self, f, state, dt: float):
        k1, obs = f(state)
        k2, _ = f(state.axpy(k1, 0.5 * dt))
        k3, _ = f(state.axpy(k2, 0.5 * dt))
        k4, _ = f(state.axpy(k3, dt))
        out = state.axpy(k1, dt / 6.0).axpy(k2, dt / 3.0).axpy(k3, dt / 3.0).axpy(k4, dt / 6.0)
        return out, obs
