"""Forward simulation from excitations: the ``neuromotor simulate`` job as a library function.

Runs the arm open loop from given joint angles, velocities and activations under constant or
time-varying excitations, and tabulates the result with the column names of OpenSim's
``thelen_forward_sim_passive.csv`` (degrees at this edge, SI otherwise).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from .plant.arm import Arm, Trajectory
from .units import DEG

__all__ = [
    "ExcitationSchedule",
    "simulate",
    "trajectory_table",
    "write_table_csv",
    "read_excitations_csv",
]


@dataclass(frozen=True)
class ExcitationSchedule:
    """Excitations as a piecewise-linear function of time.

    Attributes:
        time_s: (K,) increasing knot times, s (K = 1 means constant).
        values: (K, 9) excitations in [0, 1] at the knots, muscle order of the arm.
    """

    time_s: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=np.float64)
        v = np.asarray(self.values, dtype=np.float64)
        if t.ndim != 1 or v.ndim != 2 or v.shape[0] != t.shape[0] or t.shape[0] == 0:
            raise ValueError(
                f"time_s must be (K,) and values (K, muscles) with K >= 1, got {t.shape} and "
                f"{v.shape}"
            )
        if not (np.isfinite(t).all() and np.isfinite(v).all()):
            raise ValueError("excitation schedule contains non-finite values")
        if np.any(np.diff(t) <= 0):
            raise ValueError("excitation times must be strictly increasing")
        if v.min() < 0 or v.max() > 1:
            raise ValueError(
                f"excitations must be in [0, 1], got values in [{v.min():g}, {v.max():g}]"
            )

    @classmethod
    def constant(cls, values: Sequence[float]) -> ExcitationSchedule:
        """The same excitation at every time."""
        return cls(np.zeros(1), np.asarray(values, dtype=np.float64)[None, :])

    def sample(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 9) excitations at times ``t`` (held at the end values outside the knots)."""
        if self.time_s.shape[0] == 1:
            return np.repeat(self.values, len(t), axis=0)
        cols = [np.interp(t, self.time_s, self.values[:, j]) for j in range(self.values.shape[1])]
        return np.stack(cols, -1)


def constant_excitations(arm: Arm, named: Mapping[str, float]) -> ExcitationSchedule:
    """A constant schedule from ``{muscle name: excitation}``; unnamed muscles get 0."""
    names = arm.muscle_names
    values = np.zeros(len(names))
    for name, value in named.items():
        if name not in names:
            raise ValueError(f"unknown muscle {name!r}; allowed: {', '.join(names)}")
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"excitation of {name} must be in [0, 1], got {value!r}")
        values[names.index(name)] = value
    return ExcitationSchedule.constant(values)


def read_excitations_csv(path: str, muscle_names: Sequence[str]) -> ExcitationSchedule:
    """Read a time-varying excitation schedule.

    The CSV has a ``time_s`` column and one column per excited muscle (any subset of
    ``muscle_names``; missing muscles get 0); values are interpolated linearly in time.
    """
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ValueError(f"cannot read excitations CSV {path!r}: {exc.strerror}") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise ValueError(f"excitations CSV {path!r} needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    if "time_s" not in header:
        raise ValueError(f"excitations CSV {path!r} has no 'time_s' column (header: {header})")
    unknown = [h for h in header if h != "time_s" and h not in muscle_names]
    if unknown:
        raise ValueError(
            f"excitations CSV {path!r}: unknown column(s) {unknown}; allowed: time_s, "
            f"{', '.join(muscle_names)}"
        )
    data = []
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise ValueError(
                f"excitations CSV {path!r} line {i}: {len(r)} fields, expected {len(header)}"
            )
        try:
            data.append([float(c) for c in r])
        except ValueError:
            raise ValueError(
                f"excitations CSV {path!r} line {i}: non-numeric value in {r}"
            ) from None
    arr = np.asarray(data)
    t = arr[:, header.index("time_s")]
    values = np.zeros((len(t), len(muscle_names)))
    for j, h in enumerate(header):
        if h != "time_s":
            values[:, list(muscle_names).index(h)] = arr[:, j]
    try:
        return ExcitationSchedule(t, values)
    except ValueError as exc:
        raise ValueError(f"excitations CSV {path!r}: {exc}") from None


def simulate(
    arm: Arm,
    q0_rad: Sequence[float],
    qd0_radps: Sequence[float],
    a0: float,
    excitations: ExcitationSchedule,
    duration_s: float,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
) -> Trajectory:
    """One forward simulation (batch 1) from rest values; returns the recorded trajectory.

    Args:
        arm: the plant.
        q0_rad: (2,) initial joint angles, rad.
        qd0_radps: (2,) initial joint velocities, rad/s.
        a0: initial activation of every muscle, in [a_min, 1].
        excitations: excitation schedule (sampled at the start of every step).
        duration_s: simulated time, s (> 0); rounded to a whole number of steps.
        dtype: tensor type of the rollout.
        device: device of the rollout.
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be positive (s), got {duration_s!r}")
    steps = int(round(duration_s / arm.dt))
    if steps < 1:
        raise ValueError(f"duration {duration_s} s is shorter than one step dt = {arm.dt} s")
    arm = arm.to(dtype=dtype, device=device)
    q0 = torch.tensor([list(q0_rad)], dtype=dtype, device=device)
    qd0 = torch.tensor([list(qd0_radps)], dtype=dtype, device=device)
    state0 = arm.rest_state(q0, float(a0), qd=qd0)
    t = np.arange(steps) * arm.dt
    u = torch.as_tensor(excitations.sample(t), dtype=dtype, device=device).unsqueeze(1)
    with torch.no_grad():
        return arm.rollout(state0, u, record=True)


def trajectory_table(
    traj: Trajectory, muscle_names: Sequence[str], report_every_s: float, dt: float
) -> dict[str, np.ndarray]:
    """Columns of the OpenSim forward-simulation CSV (batch element 0), every ``report_every_s``."""
    every = report_every_s / dt
    if not (math.isfinite(every) and every >= 1 and abs(every - round(every)) < 1e-6):
        raise ValueError(
            f"report interval must be a positive multiple of dt = {dt} s, got {report_every_s!r}"
        )
    idx = np.arange(0, traj.q.shape[0], int(round(every)))

    def col(x):
        return x.detach().cpu().double().numpy()[idx, 0]

    table = {
        "time_s": traj.time_s.detach().cpu().double().numpy()[idx],
        "shoulder_elv_deg": col(traj.q[..., 0]) / DEG,
        "elbow_flexion_deg": col(traj.q[..., 1]) / DEG,
        "shoulder_elv_speed_degps": col(traj.qd[..., 0]) / DEG,
        "elbow_flexion_speed_degps": col(traj.qd[..., 1]) / DEG,
    }
    for j, name in enumerate(muscle_names):
        table[f"{name}_activation"] = col(traj.activation[..., j])
        table[f"{name}_fiber_length_m"] = col(traj.fiber_length_m[..., j])
        table[f"{name}_tendon_force_N"] = col(traj.tendon_force_N[..., j])
    table["hand_x_m"] = col(traj.hand_position_m[..., 0])
    table["hand_y_m"] = col(traj.hand_position_m[..., 1])
    return table


def write_table_csv(table: Mapping[str, np.ndarray], path: str) -> None:
    """Write a column table as CSV (9 significant digits)."""
    cols = list(table)
    n = len(table[cols[0]])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(n):
            w.writerow([f"{float(table[c][i]):.9g}" for c in cols])
