"""Thelen 2003 Hill-type muscles (OpenSim ``Thelen2003Muscle``): parameters, activation dynamics,
pennation, and the rigid and compliant tendon models.

The muscles share the curve constants of :class:`~neuromotor.plant.curves.ThelenCurves`; their own
parameters come from a :class:`MuscleTable` and become ``(n_muscles,)`` buffers of
:class:`ThelenMuscles`. A tendon model (:class:`RigidTendon` or :class:`CompliantTendon`) turns
activation and musculotendon length/velocity into tendon force (paper eqs. 2-3). Everything is
batched ``(batch, n_muscles)``, float32 or float64, any device, and differentiable.

Fibre geometry follows OpenSim's ``MuscleFixedWidthPennationModel``: constant fibre height
``h = l_opt sin(alpha0)``, pennation capped at ``alpha_max`` (acos(0.1) by default) and fibre
length clamped below at ``l_min = h / sin(alpha_max)``. For unpennated fibres (``h = 0``) OpenSim's
bound is 0; here it is ``0.01 l_opt`` so that no expression divides by zero.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields
from typing import ClassVar, NamedTuple

import torch
from torch import nn

from neuromotor.plant import curves as _c
from neuromotor.plant._cache import per_dtype
from neuromotor.plant.curves import ThelenCurves
from neuromotor.plant.data import data_path, read_csv

__all__ = [
    "MUSCLE_NAMES",
    "ThelenCurves",
    "MuscleTable",
    "MuscleConstants",
    "ThelenMuscles",
    "MuscleForces",
    "RigidTendon",
    "CompliantTendon",
]

MUSCLE_NAMES = ("DELT1", "DELT3", "TMIN", "PECM2", "TRIlong", "TRIlat", "BIClong", "BRA", "BRD")
"""Muscle order used everywhere in neuromotor."""

_OSIM_FILE = "mobl41_2dof_9musc_thelen.osim"
_MIN_STRAIGHT_FIBER = 0.01  # lower bound of an unpennated fibre's length, in l_opt
# allowed range (low, high, low included) of each MuscleTable field
_RANGES = {
    "max_isometric_force_N": (0.0, math.inf, False),
    "optimal_fiber_length_m": (0.0, math.inf, False),
    "tendon_slack_length_m": (0.0, math.inf, False),
    "pennation_angle_at_optimal_rad": (0.0, math.pi / 2, True),
    "max_contraction_velocity_lopt_per_s": (0.0, math.inf, False),
    "activation_time_constant_s": (0.0, math.inf, False),
    "deactivation_time_constant_s": (0.0, math.inf, False),
    "minimum_activation": (0.0, 1.0, False),
}


@dataclass(frozen=True)
class MuscleTable:
    """Per-muscle parameters; every field is a tuple with one entry per muscle of ``names``.

    Attributes:
        names: muscle names.
        max_isometric_force_N: F0, N.
        optimal_fiber_length_m: l_opt, m.
        tendon_slack_length_m: l_slack, m.
        pennation_angle_at_optimal_rad: alpha0, rad, in [0, pi/2).
        max_contraction_velocity_lopt_per_s: V_max, optimal fibre lengths per second.
        activation_time_constant_s: tau_act of eq. (1), s.
        deactivation_time_constant_s: tau_deact of eq. (1), s.
        minimum_activation: a_min, in (0, 1) (the compliant tendon divides by activation).
    """

    names: tuple[str, ...]
    max_isometric_force_N: tuple[float, ...]
    optimal_fiber_length_m: tuple[float, ...]
    tendon_slack_length_m: tuple[float, ...]
    pennation_angle_at_optimal_rad: tuple[float, ...]
    max_contraction_velocity_lopt_per_s: tuple[float, ...]
    activation_time_constant_s: tuple[float, ...]
    deactivation_time_constant_s: tuple[float, ...]
    minimum_activation: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.names)
        if n == 0 or len(set(self.names)) != n:
            raise ValueError(f"MuscleTable.names must be non-empty and unique, got {self.names!r}")
        for name, (low, high, closed) in _RANGES.items():
            values = getattr(self, name)
            if len(values) != n:
                raise ValueError(f"MuscleTable.{name} has {len(values)} entries, expected {n}")
            for muscle, v in zip(self.names, values, strict=True):
                if not (v < high and (v >= low if closed else v > low)):
                    bracket = "[" if closed else "("
                    raise ValueError(
                        f"MuscleTable.{name} of {muscle} is {v!r}; allowed: "
                        f"{bracket}{low:g}, {high:g})"
                    )

    @classmethod
    def mobl41(cls, names: tuple[str, ...] = MUSCLE_NAMES) -> MuscleTable:
        """The muscles of the reduced Thelen model ``mobl41_2dof_9musc_thelen.osim``.

        F0, l_opt, l_slack, alpha0 and V_max are MoBL-ARMS 4.1 values from
        ``muscles_mobl41.csv``; tau_act (0.01 s), tau_deact (0.04 s) and a_min (0.01) are read
        from the reduced ``.osim`` file (the CSV describes the original Millard2012 muscles,
        whose a_min is 0).

        Args:
            names: the muscles to keep, in the order wanted (default: all nine).
        """
        rows = read_csv("muscles_mobl41.csv")
        row = [list(rows["muscle"]).index(m) for m in MUSCLE_NAMES]
        with data_path(_OSIM_FILE).open("r") as fh:
            osim = {m.get("name"): m for m in ET.parse(fh).getroot().iter("Thelen2003Muscle")}

        def csv_col(key: str) -> tuple[float, ...]:
            return tuple(float(rows[key][i]) for i in row)

        def osim_col(tag: str) -> tuple[float, ...]:
            return tuple(float(osim[m].findtext(tag)) for m in MUSCLE_NAMES)

        table = cls(
            names=MUSCLE_NAMES,
            max_isometric_force_N=csv_col("max_isometric_force_N"),
            optimal_fiber_length_m=csv_col("optimal_fiber_length_m"),
            tendon_slack_length_m=csv_col("tendon_slack_length_m"),
            pennation_angle_at_optimal_rad=csv_col("pennation_angle_at_optimal_rad"),
            max_contraction_velocity_lopt_per_s=csv_col("max_contraction_velocity_Lopt_per_s"),
            activation_time_constant_s=osim_col("activation_time_constant"),
            deactivation_time_constant_s=osim_col("deactivation_time_constant"),
            minimum_activation=osim_col("minimum_activation"),
        )
        return table.select(names)

    def select(self, names: tuple[str, ...]) -> MuscleTable:
        """The table restricted to ``names``, in that order (ValueError for an unknown name)."""
        names = tuple(names)
        unknown = [m for m in names if m not in self.names]
        if unknown or not names:
            raise ValueError(f"unknown muscle name(s) {unknown!r}; allowed: {self.names!r}")
        idx = [self.names.index(m) for m in names]
        columns = (tuple(getattr(self, f.name)[i] for i in idx) for f in fields(self)[1:])
        return MuscleTable(names, *columns)


class MuscleConstants(NamedTuple):
    """Per-muscle constants of :class:`ThelenMuscles`, each (n_muscles,), in one dtype."""

    max_isometric_force_N: torch.Tensor  # F0, N
    optimal_fiber_length_m: torch.Tensor  # l_opt, m
    tendon_slack_length_m: torch.Tensor  # l_slack, m
    max_contraction_velocity_lopt_per_s: torch.Tensor  # V_max, l_opt / s
    activation_time_constant_s: torch.Tensor  # tau_act, s
    deactivation_time_constant_s: torch.Tensor  # tau_deact, s
    minimum_activation: torch.Tensor  # a_min
    fiber_height_m: torch.Tensor  # h = l_opt sin(alpha0), m
    min_fiber_length_m: torch.Tensor  # l_min = max(h / sin(alpha_max), 0.01 l_opt), m
    min_fiber_length_along_tendon_m: torch.Tensor  # sqrt(l_min^2 - h^2), m
    max_fiber_velocity_mps: torch.Tensor  # V_max l_opt, m/s


class ThelenMuscles(nn.Module):
    """The muscles' parameters (``(n_muscles,)`` buffers), curves and activation dynamics.

    Args:
        table: per-muscle parameters (default ``MuscleTable.mobl41()``).
        curves: curve constants (default ``ThelenCurves.reduced_model()``).
    """

    def __init__(self, table: MuscleTable | None = None, curves: ThelenCurves | None = None):
        super().__init__()
        self.table = MuscleTable.mobl41() if table is None else table
        self.curves = ThelenCurves.reduced_model() if curves is None else curves
        self.names = self.table.names
        t = self.table
        alpha_max = self.curves.maximum_pennation_angle_rad
        for m, alpha0 in zip(self.names, t.pennation_angle_at_optimal_rad, strict=True):
            if not alpha0 < alpha_max:
                raise ValueError(
                    f"pennation_angle_at_optimal_rad of {m} is {alpha0!r}; allowed: "
                    f"[0, maximum_pennation_angle_rad = {alpha_max:g})"
                )
        for name in MuscleConstants._fields[:7]:  # the fields shared with MuscleTable
            self.register_buffer(name, torch.tensor(getattr(t, name), dtype=torch.float64))
        alpha0 = torch.tensor(t.pennation_angle_at_optimal_rad, dtype=torch.float64)
        height = self.optimal_fiber_length_m * torch.sin(alpha0)
        l_min = torch.maximum(
            height / math.sin(alpha_max), _MIN_STRAIGHT_FIBER * self.optimal_fiber_length_m
        )
        self.register_buffer("fiber_height_m", height)  # h = l_opt sin(alpha0)
        self.register_buffer("min_fiber_length_m", l_min)
        self.register_buffer("min_fiber_length_along_tendon_m", torch.sqrt(l_min**2 - height**2))

    def constants(self, like: torch.Tensor, batch_last: bool = False) -> MuscleConstants:
        """The (n,) buffers cast to the dtype and device of ``like`` (they are stored in float64).

        With ``batch_last`` each constant has shape (n, 1), for (n, batch) tensors. Cached per
        dtype, device and layout while the buffers are unchanged (``plant/_cache.py``).
        """

        def build():
            f = {"dtype": like.dtype, "device": like.device}
            k = [getattr(self, name).to(**f) for name in MuscleConstants._fields[:-1]]
            v_max = self.max_contraction_velocity_lopt_per_s * self.optimal_fiber_length_m
            k.append(v_max.to(**f))
            return MuscleConstants(*(c[:, None] if batch_last else c for c in k))

        return per_dtype(self, like, build, tag=batch_last)

    def _apply(self, fn, *args, **kwargs):
        self.__dict__.pop("_per_dtype", None)  # cached casts of the buffers
        return super()._apply(fn, *args, **kwargs)

    @property
    def n_muscles(self) -> int:
        """Number of muscles."""
        return len(self.names)

    # --- normalized curves, elementwise -----------------------------------------------------
    def active_force_length(self, l_norm: torch.Tensor) -> torch.Tensor:
        """f_L of the normalized fibre length ``l_norm`` (see ``curves.active_force_length``)."""
        return _c.active_force_length(l_norm, self.curves)

    def passive_force_length(self, l_norm: torch.Tensor) -> torch.Tensor:
        """f_PE of the normalized fibre length ``l_norm``."""
        return _c.passive_force_length(l_norm, self.curves)

    def tendon_force_length(self, strain: torch.Tensor) -> torch.Tensor:
        """f_T of the tendon strain ``l_T / l_slack - 1``."""
        return _c.tendon_force_length(strain, self.curves)

    def force_velocity(self, v_norm: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """f_V(v~, a) with v~ = v_M / (V_max l_opt); ``a`` is clamped to [a_min, 1] first."""
        return _c.force_velocity(v_norm, self.clamp_activation(a), self.curves)

    def force_velocity_inverse(self, fv: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """v~ giving the multiplier ``fv`` (linearly extrapolated outside [0, 0.95 Flen])."""
        return _c.force_velocity_inverse(fv, self.clamp_activation(a), self.curves)

    # --- activation, eq. (1) ----------------------------------------------------------------
    def clamp_activation(self, a: torch.Tensor) -> torch.Tensor:
        """(batch, n) activation clamped to [a_min, 1], as OpenSim uses it for force."""
        k = self.constants(a)
        return torch.maximum(a.clamp(max=1.0), k.minimum_activation)

    def activation_rate(self, u: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """da/dt of eq. (1), reproducing OpenSim 4.6's Thelen2003Muscle trajectories.

        ``da/dt = (u - a) / tau`` with the excitation clamped to [0, 1] and ``tau = tau_act
        (0.5 + 1.5 a)`` when ``u > a``, ``tau_deact / (0.5 + 1.5 a)`` otherwise (``a`` clamped
        to [a_min, 1] inside tau). Activation is floored at a_min: at or below a_min the rate
        is ``max(da/dt, (a_min - a) / tau)``, so a decay stops on reaching a_min (in finite time,
        as in OpenSim's forward simulation, where u = 0 takes a from 0.05 to 0.01 in 0.12 s)
        and a state below a_min is pulled back. Above 1 the rate is negative.

        Args:
            u: (batch, n) excitation (any real; clamped to [0, 1]).
            a: (batch, n) activation.

        Returns:
            (batch, n) da/dt, 1/s.
        """
        k = self.constants(a)
        u_c = u.clamp(0.0, 1.0)
        a_c = self.clamp_activation(a)
        scale = 0.5 + 1.5 * a_c
        tau = torch.where(
            u_c > a_c,
            k.activation_time_constant_s * scale,
            k.deactivation_time_constant_s / scale,
        )
        rate = (u_c - a) / tau  # eq. (1)
        floor = a <= k.minimum_activation
        return torch.where(floor, torch.maximum(rate, (k.minimum_activation - a) / tau), rate)

    # --- fibre geometry ---------------------------------------------------------------------
    def fiber_geometry(self, l_m: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Clamped fibre length and sin/cos of its pennation angle (constant height h).

        Returns:
            (l_c, sin_alpha, cos_alpha), each (batch, n); ``l_c = max(l_m, l_min)`` in m.
        """
        k = self.constants(l_m)
        l_c = torch.maximum(l_m, k.min_fiber_length_m)
        sin_max = math.sin(self.curves.maximum_pennation_angle_rad)
        sin_a = (k.fiber_height_m / l_c).clamp(max=sin_max)
        return l_c, sin_a, torch.sqrt(1.0 - sin_a**2)

    def pennation(self, l_m: torch.Tensor) -> torch.Tensor:
        """alpha = asin(h / l_M), capped at the maximum pennation angle, rad, (batch, n)."""
        return torch.asin(self.fiber_geometry(l_m)[1])

    def rigid_fiber_length(self, l_mt: torch.Tensor) -> torch.Tensor:
        """Fibre length with the tendon at slack: sqrt((l_MT - l_slack)^2 + h^2) >= l_min, m."""
        return self.rigid_fiber(l_mt)[0]

    def rigid_fiber(self, l_mt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Fibre length, cos(pennation) and whether the fibre is above l_min, tendon at slack.

        The fibre spans ``l_at = max(l_MT - l_slack, sqrt(l_min^2 - h^2))`` along the tendon
        at the constant height h, so ``l_M = hypot(l_at, h) >= l_min`` and
        ``cos(alpha) = l_at / l_M`` (the pennation cap of ``fiber_geometry`` is inactive there:
        ``h / l_M <= h / l_min <= sin(alpha_max)``).

        Returns:
            (l_M, cos_alpha, taut), each (batch, n); ``taut``: ``l_MT - l_slack`` above the
            bound (the fibre length follows the path).
        """
        k = self.constants(l_mt)
        l_at = l_mt - k.tendon_slack_length_m
        taut = l_at > k.min_fiber_length_along_tendon_m
        l_at = torch.maximum(l_at, k.min_fiber_length_along_tendon_m)
        l_m = torch.hypot(l_at, k.fiber_height_m)
        return l_m, l_at / l_m, taut


@dataclass(frozen=True)
class MuscleForces:
    """Output of a tendon model, all (batch, n_muscles).

    Attributes:
        tendon_force_N: F_T, N (>= 0 for a compliant tendon).
        fiber_length_m: l_M, m (geometric for the rigid tendon, the clamped state otherwise).
        fiber_velocity_mps: v_M = d l_M / dt, m/s (for the compliant tendon the state derivative).
    """

    tendon_force_N: torch.Tensor
    fiber_length_m: torch.Tensor
    fiber_velocity_mps: torch.Tensor


@dataclass(frozen=True)
class RigidTendon:
    """Inextensible tendon: l_T = l_slack, so the fibre length follows the path length."""

    has_state: ClassVar[bool] = False

    def initial_fiber_length(self, muscles, a, l_mt, v_mt) -> torch.Tensor:
        """(batch, n) geometric fibre length, m (``a``, ``v_mt`` unused)."""
        return muscles.rigid_fiber_length(l_mt)

    def forces(self, muscles: ThelenMuscles, a, l_m, l_mt, v_mt) -> MuscleForces:
        """F_T = F0 (a f_L f_V + f_PE) cos(alpha) (eqs. 2-3); ``l_m`` is ignored.

        Args:
            muscles: the muscles.
            a: (batch, n) activation (clamped to [a_min, 1]).
            l_m: unused (recomputed from ``l_mt``).
            l_mt: (batch, n) musculotendon length, m.
            v_mt: (batch, n) musculotendon lengthening velocity, m/s.
        """
        m = muscles
        k = m.constants(l_mt)
        l_fib, cos_a, taut = m.rigid_fiber(l_mt)
        # d/dt of l_MT = l_slack + l_M cos(alpha) at constant h gives v_M = v_MT cos(alpha)
        v_fib = v_mt * (cos_a * taut)
        l_norm = l_fib / k.optimal_fiber_length_m
        v_norm = v_fib / k.max_fiber_velocity_mps
        a_c = m.clamp_activation(a)
        active = a_c * m.active_force_length(l_norm) * _c.force_velocity(v_norm, a_c, m.curves)
        f_t = k.max_isometric_force_N * (active + m.passive_force_length(l_norm)) * cos_a  # eq. (3)
        return MuscleForces(f_t, l_fib, v_fib)

    def advance_fiber_length(self, muscles, a, l_m, l_mt, v_mt, dt: float) -> torch.Tensor:
        """Fibre length at the end of a step of ``dt`` s: geometric at ``l_mt + v_mt dt``."""
        return muscles.rigid_fiber_length(l_mt + v_mt * dt)


@dataclass(frozen=True)
class CompliantTendon:
    """Elastic tendon (OpenSim Thelen2003Muscle): the fibre length is a state.

    Given a, l_M and l_MT, the tendon strain gives F_T; eq. (3) solved for the force-velocity
    multiplier, ``f_V = (f_T / cos(alpha) - f_PE) / (a f_L)``, is inverted to the fibre velocity.
    At the minimum fibre length a shortening velocity is set to 0 (OpenSim's clamp).

    The fibre ODE is stiff: |d v_M / d l_M| is up to ~5e3 1/s at equilibrium with a = a_min and
    up to ~5e5 1/s away from it (linear f_V extrapolation), so explicit Euler needs dt below
    ~0.4 ms near equilibrium and ~10 us in transients; at 1 ms it diverges. ``advance_fiber_length``
    therefore takes ``substeps`` linearly implicit (Rosenbrock-Euler) sub-steps per call,
    ``l <- l + h v / (1 - h min(dv/dl, 0))``, stable at any step and first-order accurate: the
    tendon-force error halves with each doubling of ``substeps``. At dt = 1 ms against OpenSim's
    passive forward simulation it is up to 11 N (5.5% F0) with one sub-step and 2.6 N (0.3% F0)
    with the default four; after an abrupt activation onset, up to ~6% F0 with one sub-step.
    ``l_MT`` moves linearly (constant ``v_MT``) and is evaluated at the end of each sub-step;
    ``semi_implicit=False`` gives explicit Euler sub-steps evaluated at their start.

    Attributes:
        substeps: sub-steps per ``advance_fiber_length`` call, >= 1.
        semi_implicit: linearly implicit (True) or explicit (False) sub-steps.
        equilibrium_iterations: safeguarded Newton iterations of ``initial_fiber_length``.
    """

    substeps: int = 4
    semi_implicit: bool = True
    equilibrium_iterations: int = 40
    has_state: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for name in ("substeps", "equilibrium_iterations"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"CompliantTendon.{name} must be an integer >= 1, got {v!r}")
        if not isinstance(self.semi_implicit, bool):
            raise ValueError(
                f"CompliantTendon.semi_implicit must be a bool, got {self.semi_implicit!r}"
            )

    @staticmethod
    def _evaluate(m: ThelenMuscles, a, l_m, l_mt, slope: bool = False):
        """(F_T, l_c, v_M[, d v_M / d l_M]) of the compliant fibre."""
        k = m.constants(l_mt)
        c = m.curves
        a_c = m.clamp_activation(a)
        l_c, sin_a, cos_a = m.fiber_geometry(l_m)
        strain = (l_mt - l_c * cos_a) / k.tendon_slack_length_m - 1.0
        f_t = m.tendon_force_length(strain)
        l_norm = l_c / k.optimal_fiber_length_m
        f_pe = m.passive_force_length(l_norm)
        f_l = m.active_force_length(l_norm).clamp(min=1e-12)  # floor only beyond ~4 l_opt
        fv = (f_t / cos_a - f_pe) / (a_c * f_l)  # eq. (3) solved for f_V
        v_scale = k.max_fiber_velocity_mps
        v_norm = _c.force_velocity_inverse(fv, a_c, c)
        at_min = (l_m <= k.min_fiber_length_m) & (v_norm <= 0)
        v_fib = torch.where(at_min, 0.0 * v_norm, v_norm * v_scale)
        out = (k.max_isometric_force_N * f_t, l_c, v_fib)
        if not slope:
            return out
        l_opt = k.optimal_fiber_length_m
        d_ft = -_c.tendon_force_length_derivative(strain, c) / (k.tendon_slack_length_m * cos_a)
        d_inv_cos = -(sin_a**2) / (l_c * cos_a**3)
        d_fpe = _c.passive_force_length_derivative(l_norm, c) / l_opt
        d_fl = _c.active_force_length_derivative(l_norm, c) / l_opt
        d_fv = (d_ft / cos_a + f_t * d_inv_cos - d_fpe) / (a_c * f_l) - fv * d_fl / f_l
        dv = v_scale * _c.force_velocity_inverse_derivative(fv, a_c, c) * d_fv
        return out + (torch.where(at_min, 0.0 * dv, dv),)

    def forces(self, muscles: ThelenMuscles, a, l_m, l_mt, v_mt) -> MuscleForces:
        """Tendon force and fibre velocity d l_M / dt of the fibre state ``l_m``.

        Args:
            muscles: the muscles.
            a: (batch, n) activation (clamped to [a_min, 1]).
            l_m: (batch, n) fibre length state, m (clamped to >= l_min).
            l_mt: (batch, n) musculotendon length, m.
            v_mt: unused (the fibre velocity follows from the force balance).
        """
        return MuscleForces(*self._evaluate(muscles, a, l_m, l_mt))

    def advance_fiber_length(self, muscles, a, l_m, l_mt, v_mt, dt: float) -> torch.Tensor:
        """Fibre length after ``dt`` s, with ``l_MT(t) = l_mt + v_mt t`` and ``a`` held.

        Returns:
            (batch, n) fibre length, m, clamped to >= l_min.
        """
        h = dt / self.substeps
        l_min = muscles.constants(l_m).min_fiber_length_m
        for j in range(self.substeps):
            if self.semi_implicit:
                _, _, v, dv = self._evaluate(muscles, a, l_m, l_mt + v_mt * (h * (j + 1)), True)
                l_m = l_m + h * v / (1.0 - h * dv.clamp(max=0.0))
            else:
                l_m = l_m + h * self._evaluate(muscles, a, l_m, l_mt + v_mt * (h * j))[2]
            l_m = torch.maximum(l_m, l_min)
        return l_m

    def initial_fiber_length(self, muscles: ThelenMuscles, a, l_mt, v_mt) -> torch.Tensor:
        """Static equilibrium fibre length, like OpenSim's ``equilibrateMuscles`` at rest.

        Solves ``(a f_L + f_PE) cos(alpha) = f_T`` (eq. 3 with f_V = 1; ``v_mt`` is ignored)
        by a fixed number of bracketed Newton steps between l_min and the slack-tendon length,
        without gradient; the result then carries the implicit-function-theorem gradient
        ``dl/dtheta = -(dr/dtheta) / (dr/dl)`` with respect to ``a``, ``l_mt`` and the buffers.
        Where the fibre force exceeds the tendon force even at l_min the answer is l_min
        (OpenSim's "fiber at lower bound" case).

        Returns:
            (batch, n) fibre length, m.
        """
        m = muscles
        k = m.constants(l_mt)
        a_c = m.clamp_activation(a)
        with torch.no_grad():
            lo = torch.broadcast_to(k.min_fiber_length_m, l_mt.shape).clone()
            hi = m.rigid_fiber_length(l_mt)
            at_bound = self._residual(m, a_c, lo, l_mt)[0] >= 0
            x = m.rigid_fiber_length(l_mt - 0.01 * k.tendon_slack_length_m)  # OpenSim's guess
            for _ in range(self.equilibrium_iterations):
                r, dr = self._residual(m, a_c, x, l_mt)
                neg = r < 0
                lo, hi = torch.where(neg, x, lo), torch.where(neg, hi, x)
                newton = x - r / torch.where(dr > 0, dr, torch.ones_like(dr))
                ok = (dr > 0) & (newton > lo) & (newton < hi)
                x = torch.where(ok, newton, 0.5 * (lo + hi))
            x = torch.where(at_bound, lo, x)
        r, dr = self._residual(m, a_c, x, l_mt)
        dr = dr.detach()
        step = (r - r.detach()) / torch.where(dr != 0, dr, torch.ones_like(dr))
        return torch.where(at_bound, x, x - step)

    @staticmethod
    def _residual(m: ThelenMuscles, a_c, l_m, l_mt):
        """r = (a f_L + f_PE) cos(alpha) - f_T (in F0) and dr / dl_M (1/m)."""
        k = m.constants(l_mt)
        c = m.curves
        l_c, sin_a, cos_a = m.fiber_geometry(l_m)
        strain = (l_mt - l_c * cos_a) / k.tendon_slack_length_m - 1.0
        l_norm = l_c / k.optimal_fiber_length_m
        fiber = a_c * m.active_force_length(l_norm) + m.passive_force_length(l_norm)
        r = fiber * cos_a - m.tendon_force_length(strain)
        d_fiber = (
            a_c * _c.active_force_length_derivative(l_norm, c)
            + _c.passive_force_length_derivative(l_norm, c)
        ) / k.optimal_fiber_length_m
        d_tendon = _c.tendon_force_length_derivative(strain, c) / (k.tendon_slack_length_m * cos_a)
        return r, d_fiber * cos_a + fiber * sin_a**2 / (l_c * cos_a) + d_tendon
