"""Integrators: convergence order fitted against the exact solution of an oscillator."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from neuromotor.plant.integrators import RK4, ExplicitEuler, SemiImplicitEuler


@dataclass(frozen=True)
class _State:
    q: torch.Tensor
    qd: torch.Tensor
    c: torch.Tensor  # a first-order field: dc/dt = -c

    def axpy(self, d, h):
        return _State(self.q + h * d.q, self.qd + h * d.qd, self.c + h * d.c)

    def replace(self, **kw):
        return dataclasses.replace(self, **kw)


def _f(s):
    # q'' = -q (unit oscillator), c' = -c
    return _State(s.qd, -s.q, -s.c), None


def _error(integrator, dt, T=1.0):
    s = _State(
        torch.tensor([1.0], dtype=torch.float64),
        torch.zeros(1, dtype=torch.float64),
        torch.ones(1, dtype=torch.float64),
    )
    n = int(round(T / dt))
    for _ in range(n):
        s, _ = integrator.step(_f, s, dt)
    return max(
        abs(s.q.item() - math.cos(T)),
        abs(s.qd.item() + math.sin(T)),
        abs(s.c.item() - math.exp(-T)),
    )


@pytest.mark.parametrize(
    "integrator, order, tol",
    [(ExplicitEuler(), 1, 0.15), (SemiImplicitEuler(), 1, 0.15), (RK4(), 4, 0.15)],
)
def test_convergence_order(integrator, order, tol):
    dts = np.array([0.02, 0.01, 0.005])
    if order == 4:
        dts = np.array([0.1, 0.05, 0.025])
    errs = np.array([_error(integrator, dt) for dt in dts])
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - order) < tol * order, (slope, errs)
    assert integrator.order == order


def test_semi_implicit_euler_is_symplectic_on_the_oscillator():
    # symplectic Euler keeps the energy error bounded over many periods; explicit Euler grows it
    def energy_after(integrator, periods=20, dt=0.01):
        s = _State(
            torch.tensor([1.0], dtype=torch.float64),
            torch.zeros(1, dtype=torch.float64),
            torch.ones(1, dtype=torch.float64),
        )
        for _ in range(int(periods * 2 * math.pi / dt)):
            s, _ = integrator.step(_f, s, dt)
        return 0.5 * (s.q.item() ** 2 + s.qd.item() ** 2)

    assert abs(energy_after(SemiImplicitEuler()) - 0.5) < 0.01
    assert energy_after(ExplicitEuler()) > 0.5 * 1.5
