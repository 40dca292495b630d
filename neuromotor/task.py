"""Center-out reaching (paper Sec. IV-A-1, Fig. 3): start posture, targets, input, loss eq. (32).

Frame and units: the task frame is the hand frame of the plant, OpenSim's thorax frame projected
on the sagittal plane (x anterior, y superior), in metres. Positions are in m, velocities in m/s.

Targets: ``n_targets`` (8: A-H) points equally spaced on a circle of ``radius_m`` (0.14 m) around
the hand position ``p_S`` at the start posture S. Target A lies at ``first_angle_rad`` (0:
straight anterior, +x); the others follow counter-clockwise as seen with x to the right and y up
(B anterior-superior at 45 deg, C superior at 90 deg, E posterior at 180 deg, G inferior at
270 deg).

Preparation input (a documented deviation): the paper feeds the target position; in raw metres
the inputs of different targets differ by at most ~0.03 through ``B_p`` and learning collapses to
one average reach. The input is the normalized displacement
``u = (p_target - p_S) / radius_m``: the unit circle for targets A-H, dimensionless.

Loss, eq. (32), on the hand at the end of execution:
``L = gamma1 ||p - p_d||^2 + gamma2 ||p_dot||^2`` with p in m and p_dot in m/s, gamma1 = 1
(dimensionless) and gamma2 = 0.005 s^2, so L is in m^2. With these weights a final speed of
14 mm/s costs as much as 1 mm of position error.

Resting at S and the baseline activation: during preparation the execution network does not run
and sends no command, so the arm is held at rest at S and every muscle sits at the baseline
activation ``baseline_activation`` = 0.01, the Thelen model's minimum activation (compliant
tendons start at static fibre equilibrium at that activation). Execution starts from rest
(qd = 0) at S. Gravity acts from the first execution step while the activations need about
tau_act = 10 ms to follow the excitations, so the arm starts to sag before the muscles build force;
the learned initial states have to account for that (it is part of the plant, not a transient
that is hidden).

Trajectory costs (an addition to the paper): ``trajectory=TrajectoryCost(...)`` adds weighted
terms for the path and the effort to eq. (32) (``neuromotor.trajectory``); the default
``trajectory=None`` is eq. (32) alone. ``trajectory_loss`` computes the added terms from the
sampled hand and the excitations; ``rollout.Reacher.outcome`` scores every reach with both.

Configuration: a ``CenterOutTask`` is also the task's configuration (``TrainingConfig.task``,
JSON, ``--set task.KEY=VALUE``). Made without kinematics it is an unbound specification whose
fields are checked but whose geometry (p_S, the targets, the workspace) is not available;
``task.bind(arm.kinematics)`` returns the bound task, which checks the start posture and every
target against the joint ranges. ``targets_m`` replaces the circle by an explicit list of targets
(``n_targets`` then counts them).

Reachable workspace: a target is reachable when the inverse kinematics of the fitted hand
kinematics (``HandKinematics.solve``) finds joint angles inside the joint ranges shrunk by
``joint_margin_rad`` (5 deg) on each side; the ranges are the plant's (shoulder_elv 0-120 deg,
elbow_flexion 0-130 deg, the span of the OpenSim data the plant is fitted to). Every point of the
14 cm circle around S = (50 deg, 90 deg) is reachable: over the circle the joint angles span
shoulder_elv 21-80 deg and elbow_flexion 38-124 deg, 5.9 deg from the nearest limit (elbow
flexion, for targets posterior and below p_S).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import torch

from .config import encode, register
from .plant.kinematics import HandKinematics
from .trajectory import TrajectoryCost
from .units import DEG, MM

__all__ = ["CenterOutTask", "TARGET_NAMES", "TASK_PRESETS"]

TARGET_NAMES = "ABCDEFGH"
"""Names of the eight targets of Fig. 3, in the order of ``CenterOutTask.targets()``."""

_IK_TOLERANCE_M = 1e-6

TASK_PRESETS = ("paper", "human-like")
"""Named tasks (``neuromotor train --task``): eq. (32) alone, or with ``TrajectoryCost()``."""


@register
@dataclass(frozen=True)
class CenterOutTask:
    """The center-out reaching task around the start posture S.

    Attributes:
        kinematics: the plant's ``HandKinematics`` (``arm.kinematics``): ``position(q)`` and
            ``position_and_jacobian(q)``; not part of the configuration (``to_dict``). None
            makes an unbound specification (see ``bind``).
        start_posture_rad: S as (shoulder_elv, elbow_flexion), rad (50 deg, 90 deg).
        radius_m: radius of the target circle, m (0.14); also the scale of the preparation
            input ``u`` (see ``input``), with explicit targets too.
        n_targets: number of targets on the circle (8: A-H); with ``targets_m``, their number.
        first_angle_rad: direction of target A from p_S, rad, counter-clockwise from +x.
        targets_m: explicit targets ((x, y), ...) in the task frame, m, instead of the circle
            (None: the circle).
        gamma1: weight of the squared position error in eq. (32), dimensionless (1).
        gamma2_s2: weight of the squared final speed in eq. (32), s^2 (0.005).
        baseline_activation: activation of every muscle while resting at S (0.01 = a_min).
        joint_margin_rad: a reachable target needs joint angles this far inside the joint
            ranges of the kinematics (``q_min``, ``q_max``), rad (5 deg).
        trajectory: trajectory costs added to eq. (32) (``TrajectoryCost``), or None for
            eq. (32) alone (the paper's loss, the default).
    """

    kinematics: HandKinematics | None = field(
        default=None, repr=False, compare=False, metadata={"config": False}
    )
    start_posture_rad: tuple[float, float] = (50.0 * DEG, 90.0 * DEG)
    radius_m: float = 0.14
    n_targets: int = 8
    first_angle_rad: float = 0.0
    targets_m: tuple[tuple[float, float], ...] | None = None
    gamma1: float = 1.0
    gamma2_s2: float = 0.005
    baseline_activation: float = 0.01
    joint_margin_rad: float = 5.0 * DEG
    trajectory: TrajectoryCost | None = None

    def __post_init__(self) -> None:
        if self.trajectory is not None and not isinstance(self.trajectory, TrajectoryCost):
            raise ValueError(
                f"trajectory must be a TrajectoryCost or None, got {self.trajectory!r}"
            )
        if self.kinematics is not None and not isinstance(self.kinematics, HandKinematics):
            raise ValueError(
                f"kinematics must be the plant's HandKinematics (arm.kinematics), got "
                f"{type(self.kinematics).__name__}"
            )
        if self.targets_m is not None:
            t = _explicit_targets(self.targets_m)
            object.__setattr__(self, "targets_m", t)
            object.__setattr__(self, "n_targets", len(t))
        if not (0.0 <= self.joint_margin_rad < math.inf):
            raise ValueError(f"joint_margin_rad must be >= 0, got {self.joint_margin_rad!r}")
        v = tuple(float(x) for x in self.start_posture_rad)
        if len(v) != 2 or not all(math.isfinite(x) for x in v):
            raise ValueError(f"start_posture_rad must be two finite angles (rad), got {v!r}")
        object.__setattr__(self, "start_posture_rad", v)
        if isinstance(self.n_targets, bool) or int(self.n_targets) != self.n_targets:
            raise ValueError(f"n_targets must be a positive integer, got {self.n_targets!r}")
        if self.n_targets < 1:
            raise ValueError(f"n_targets must be a positive integer, got {self.n_targets!r}")
        for name in ("radius_m", "gamma1"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)!r}")
        if not (self.gamma2_s2 >= 0 and math.isfinite(self.gamma2_s2)):
            raise ValueError(f"gamma2_s2 must be >= 0 and finite, got {self.gamma2_s2!r}")
        if not (0.01 <= self.baseline_activation <= 1.0):
            raise ValueError(
                f"baseline_activation must be in [0.01, 1] (a_min = 0.01), "
                f"got {self.baseline_activation!r}"
            )
        if self.kinematics is None:
            return  # an unbound specification: the geometry is checked by ``bind``
        lo, hi = self.allowed_range_rad
        if not all(a < b for a, b in zip(lo, hi, strict=True)):
            raise ValueError(
                f"joint_margin_rad = {self.joint_margin_rad!r} leaves nothing of the joint ranges"
            )
        if not all(a <= q <= b for a, q, b in zip(lo, self.start_posture_rad, hi, strict=True)):
            raise ValueError(
                f"start posture {_deg_txt(self.start_posture_rad)} deg is outside the allowed "
                f"joint ranges {_range_txt(lo, hi)}"
            )
        # The targets, and every point of the circle (checked every 5 deg), must be reachable.
        self.check_reachable(self.targets(dtype=torch.float64))
        if self.targets_m is None:
            angles = torch.arange(72, dtype=torch.float64) * (5.0 * DEG)
            self.check_reachable(self.circle(angles), what="circle point (every 5 deg from +x)")

    @classmethod
    def preset(cls, name: str, **changes) -> CenterOutTask:
        """A named task of ``TASK_PRESETS`` (unbound): ``"paper"`` is eq. (32) alone,
        ``"human-like"`` adds the trajectory costs ``TrajectoryCost()`` (straight, minimum-jerk
        reaches); ``changes`` replace other fields."""
        if name not in TASK_PRESETS:
            raise ValueError(f"unknown task {name!r}; allowed are {list(TASK_PRESETS)}")
        trajectory = TrajectoryCost() if name == "human-like" else None
        return cls(**{"trajectory": trajectory, **changes})

    def bind(self, kinematics: HandKinematics) -> CenterOutTask:
        """The same task bound to the plant's kinematics (checks posture and targets)."""
        return replace(self, kinematics=kinematics)

    @property
    def bound(self) -> bool:
        """Whether the task has its kinematics (an unbound one is only a specification)."""
        return self.kinematics is not None

    def _kin(self) -> HandKinematics:
        if self.kinematics is None:
            raise ValueError(
                "this CenterOutTask is an unbound specification (no kinematics): use "
                "task.bind(arm.kinematics)"
            )
        return self.kinematics

    # ------------------------------------------------------------------ geometry
    @property
    def allowed_range_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Joint ranges shrunk by the margin: ((lower), (upper)) in rad."""
        m = self.joint_margin_rad
        lo = self._kin().q_min.tolist()
        hi = self._kin().q_max.tolist()
        return (lo[0] + m, lo[1] + m), (hi[0] - m, hi[1] - m)

    def start_posture(self, dtype=None, device=None) -> torch.Tensor:
        """q_S: (2,) joint angles at S, rad (torch's default dtype unless given)."""
        return torch.tensor(self.start_posture_rad, dtype=dtype, device=device)

    def start_hand(self, dtype=None, device=None) -> torch.Tensor:
        """p_S: (2,) hand position at S in the task frame, m (computed in float64)."""
        kin = self._kin()
        q = self.start_posture(dtype=torch.float64, device=kin.coef.device)
        with torch.no_grad():
            p = kin.position(q.unsqueeze(0))[0]
        return p.to(dtype=dtype or torch.get_default_dtype(), device=device)

    def circle(self, angles_rad: torch.Tensor, radius_m: float | None = None) -> torch.Tensor:
        """Points ``p_S + r (cos angle, sin angle)``: (K, 2), m, for angles (K,) in rad."""
        r = self.radius_m if radius_m is None else radius_m
        p_S = self.start_hand(dtype=angles_rad.dtype, device=angles_rad.device)
        return p_S + r * torch.stack([torch.cos(angles_rad), torch.sin(angles_rad)], -1)

    def targets(self, dtype=None, device=None) -> torch.Tensor:
        """The targets A-H: (n_targets, 2) positions in the task frame, m (``targets_m`` if set)."""
        if self.targets_m is not None:
            t = torch.tensor(self.targets_m, dtype=torch.float64)
            return t.to(dtype=dtype or torch.get_default_dtype(), device=device)
        k = torch.arange(self.n_targets, dtype=torch.float64)
        t = self.circle(self.first_angle_rad + 2 * math.pi * k / self.n_targets)
        return t.to(dtype=dtype or torch.get_default_dtype(), device=device)

    @property
    def target_names(self) -> tuple[str, ...]:
        """'A', 'B', ... for the targets of ``targets()`` (T1, T2, ... beyond eight)."""
        if self.n_targets <= len(TARGET_NAMES):
            return tuple(TARGET_NAMES[: self.n_targets])
        return tuple(f"T{i + 1}" for i in range(self.n_targets))

    # ------------------------------------------------------------------ workspace
    def inverse(self, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint angles within the joint ranges closest to reaching ``targets`` (K, 2), m.

        Uses the kinematics' projected Gauss-Newton solver (``HandKinematics.solve``).

        Returns:
            q: (K, 2) joint angles, rad (float64); residual: (K,) distance left, m.
        """
        q, residual = self._kin().solve(_check_targets(targets).detach().to(torch.float64))
        return q, residual

    def check_reachable(self, targets: torch.Tensor, what: str = "target") -> None:
        """Raise ValueError naming the first target (K, 2), m, outside the reachable workspace."""
        targets = _check_targets(targets)
        q, residual = self.inverse(targets)
        lo, hi = self.allowed_range_rad
        lo_t = torch.tensor(lo, dtype=q.dtype, device=q.device)
        hi_t = torch.tensor(hi, dtype=q.dtype, device=q.device)
        ok = (
            (residual < _IK_TOLERANCE_M)
            & ((q >= lo_t) & (q <= hi_t)).all(-1)
            & torch.isfinite(q).all(-1)
        )
        if bool(ok.all()):
            return
        i = int((~ok).nonzero()[0, 0])
        p = [round(float(v), 4) for v in targets[i]]
        if residual[i] < _IK_TOLERANCE_M:
            how = f"it needs joint angles {_deg_txt(q[i].tolist())} deg"
        else:
            how = "no joint angles reach it"
        raise ValueError(
            f"{what} {i} at {p} m is outside the reachable workspace: {how}; allowed are "
            f"{_range_txt(lo, hi)} (joint ranges less a {self.joint_margin_rad / DEG:g} deg "
            f"margin)"
        )

    # ------------------------------------------------------------------ input and loss
    def input(self, targets: torch.Tensor) -> torch.Tensor:
        """Preparation input ``u = (p_target - p_S) / radius_m``: (batch, 2), dimensionless."""
        targets = _check_targets(targets)
        p_S = self.start_hand(dtype=targets.dtype, device=targets.device)
        return (targets - p_S) / self.radius_m

    def loss(
        self, hand_pos: torch.Tensor, hand_vel: torch.Tensor, targets: torch.Tensor
    ) -> torch.Tensor:
        """Eq. (32) per episode: ``gamma1 ||p - p_d||^2 + gamma2 ||p_dot||^2``, (batch,), m^2.

        Args:
            hand_pos: (batch, 2) final hand position, m.
            hand_vel: (batch, 2) final hand velocity, m/s.
            targets: (batch, 2) target positions p_d, m.
        """
        for name, x in (("hand_pos", hand_pos), ("hand_vel", hand_vel)):
            if not torch.is_tensor(x) or x.shape != targets.shape:
                got = tuple(x.shape) if torch.is_tensor(x) else type(x).__name__
                raise ValueError(
                    f"{name} must have the targets' shape {tuple(targets.shape)}, got {got}"
                )
        targets = _check_targets(targets)
        position = ((hand_pos - targets) ** 2).sum(-1)
        speed = (hand_vel**2).sum(-1)
        return self.gamma1 * position + self.gamma2_s2 * speed  # eq. (32)

    def trajectory_loss(
        self,
        time_s: torch.Tensor,
        hand_pos: torch.Tensor,
        hand_vel: torch.Tensor,
        z: torch.Tensor,
        targets: torch.Tensor,
    ) -> torch.Tensor:
        """The trajectory terms added to eq. (32), (batch,), m^2 (zeros without ``trajectory``).

        Args:
            time_s: (S,) hand sample times from the start of the execution, s.
            hand_pos: (S, batch, 2) sampled hand positions, m (sample 0 at p_S).
            hand_vel: (S, batch, 2) sampled hand velocities, m/s.
            z: (steps, batch, 9) the excitations of every execution step.
            targets: (batch, 2) targets, m.
        """
        targets = _check_targets(targets)
        if self.trajectory is None:
            return targets.new_zeros(targets.shape[0])
        c = self.trajectory
        start = self.start_hand(dtype=targets.dtype, device=targets.device)
        r = c.residuals(time_s, hand_pos, hand_vel, start, targets)
        return (r**2).sum(-1) + c.effort(z)

    @staticmethod
    def final_error_mm(hand_pos: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Distance from the final hand position to the target, (batch,), mm."""
        return (hand_pos - _check_targets(targets)).norm(dim=-1) / MM

    # ------------------------------------------------------------------ files and config
    def read_targets_csv(self, path: str | Path, dtype=None) -> torch.Tensor:
        """Targets from a CSV file: (K, 2) positions in the task frame, m (checked reachable).

        Two layouts are accepted (a header line names the columns):
        ``x_m,y_m``: positions in the task frame, m; or ``angle_deg,radius_m``: direction
        (deg, counter-clockwise from +x, as for A-H) and distance (m) from p_S.
        """
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"targets file {str(path)!r} does not exist")
        with path.open(newline="") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
        if not rows:
            raise ValueError(f"targets file {str(path)!r} is empty")
        header = tuple(c.strip() for c in rows[0])
        layouts = (("x_m", "y_m"), ("angle_deg", "radius_m"))
        if header not in layouts:
            raise ValueError(
                f"targets file {str(path)!r} has columns {list(header)}; allowed are "
                f"'x_m,y_m' or 'angle_deg,radius_m'"
            )
        if len(rows) == 1:
            raise ValueError(f"targets file {str(path)!r} has a header but no targets")
        values = []
        for line, row in enumerate(rows[1:], start=2):
            try:
                v = [float(c) for c in row]
            except ValueError:
                raise ValueError(
                    f"targets file {str(path)!r} line {line}: {row} is not two numbers"
                ) from None
            if len(v) != 2 or not all(math.isfinite(x) for x in v):
                raise ValueError(
                    f"targets file {str(path)!r} line {line}: {row} must be two finite numbers"
                )
            values.append(v)
        data = torch.tensor(values, dtype=torch.float64)
        if header == layouts[1]:
            if (data[:, 1] < 0).any():
                raise ValueError(f"targets file {str(path)!r}: radius_m must be >= 0")
            angle = data[:, 0] * DEG
            data = self.start_hand(dtype=torch.float64) + data[:, 1:] * torch.stack(
                [torch.cos(angle), torch.sin(angle)], -1
            )
        self.check_reachable(data)
        return data.to(dtype=dtype or torch.get_default_dtype())

    def to_dict(self) -> dict:
        """The configuration as JSON-ready values (without the kinematics module)."""
        out = {}
        for f in fields(self):
            if f.name != "kinematics":
                v = getattr(self, f.name)
                out[f.name] = encode(v) if f.name == "trajectory" else _listify(v)
        return out


def _listify(v):
    return [_listify(x) for x in v] if isinstance(v, tuple | list) else v


def _explicit_targets(targets_m) -> tuple[tuple[float, float], ...]:
    try:
        t = tuple((float(x), float(y)) for x, y in targets_m)
    except (TypeError, ValueError):
        raise ValueError(
            f"targets_m must be a list of (x, y) positions in m, got {targets_m!r}"
        ) from None
    if not t:
        raise ValueError("targets_m must hold at least one target (or be None for the circle)")
    if not all(math.isfinite(v) for p in t for v in p):
        raise ValueError(f"targets_m must be finite, got {targets_m!r}")
    return t


def _check_targets(targets) -> torch.Tensor:
    if not torch.is_tensor(targets) or targets.ndim != 2 or targets.shape[1] != 2:
        got = tuple(targets.shape) if torch.is_tensor(targets) else type(targets).__name__
        raise ValueError(f"targets must have shape (batch, 2) in m, got {got}")
    return targets


def _deg_txt(q) -> str:
    return "(" + ", ".join(f"{float(v) / DEG:.1f}" for v in q) + ")"


def _range_txt(lo, hi) -> str:
    return (
        f"shoulder_elv in [{lo[0] / DEG:.1f}, {hi[0] / DEG:.1f}] deg and elbow_flexion in "
        f"[{lo[1] / DEG:.1f}, {hi[1] / DEG:.1f}] deg"
    )
