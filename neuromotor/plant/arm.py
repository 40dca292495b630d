"""The composed musculoskeletal arm: 9 Thelen muscles on a Lagrangian 2-DOF skeleton.

One step reads as the recipe of paper Section II:
geometry (eqs. 4-5) -> activation (eq. 1) -> muscle force (eqs. 2-3) -> joint torques (eq. 5)
-> skeleton dynamics (eq. 6) -> integration.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

from . import _batch_last
from .geometry import MuscleGeometry
from .integrators import Integrator, SemiImplicitEuler
from .kinematics import HandKinematics
from .muscle import MuscleForces, RigidTendon, ThelenMuscles
from .skeleton import Skeleton

__all__ = ["Arm", "ArmState", "Observation", "Trajectory", "LAYOUTS"]

LAYOUTS = ("batch-first", "batch-last")
"""Tensor layouts of the compiled rollout (`Arm.compile`)."""


@dataclass(frozen=True)
class _Compiled:
    """A compiled rollout: ``fast`` (compiled) and ``eager`` run ``chunk_steps`` steps."""

    chunk_steps: int
    layout: str
    fast: object
    eager: object


def _axpy(x, d, h):
    if x is None or d is None:
        return x
    return x + h * d


@dataclass(frozen=True)
class ArmState:
    """State of the arm (a frozen dataclass of tensors).

    Attributes:
        q: (batch, 2) joint angles (shoulder_elv, elbow_flexion), rad.
        qd: (batch, 2) joint velocities, rad/s.
        activation: (batch, 9) muscle activations, in [a_min, 1].
        fiber_length: (batch, 9) fibre lengths, m, for a compliant tendon; None for a rigid one
            (the fibre length is then a function of q).
    """

    q: torch.Tensor
    qd: torch.Tensor
    activation: torch.Tensor
    fiber_length: torch.Tensor | None = None

    def axpy(self, d: ArmState, h: float) -> ArmState:
        """``self + h * d`` field by field (``d`` holds time derivatives)."""
        return ArmState(
            q=self.q + h * d.q,
            qd=self.qd + h * d.qd,
            activation=self.activation + h * d.activation,
            fiber_length=_axpy(self.fiber_length, d.fiber_length, h),
        )

    def replace(self, **changes) -> ArmState:
        """A copy with some fields replaced."""
        return dataclasses.replace(self, **changes)

    def detach(self) -> ArmState:
        """A copy cut from the autograd graph."""
        return ArmState(
            self.q.detach(),
            self.qd.detach(),
            self.activation.detach(),
            None if self.fiber_length is None else self.fiber_length.detach(),
        )

    @property
    def batch_size(self) -> int:
        return self.q.shape[0]


@dataclass(frozen=True)
class Observation:
    """What the arm computes on the way to its derivative, at one state.

    Attributes:
        musculotendon_length_m: (batch, 9) path lengths L_MT(q), m.
        musculotendon_velocity_mps: (batch, 9) path lengthening velocities, m/s.
        fiber_length_m: (batch, 9) fibre lengths, m.
        fiber_velocity_mps: (batch, 9) fibre lengthening velocities, m/s.
        tendon_force_N: (batch, 9) tendon forces, N.
        joint_torque_Nm: (batch, 2) muscle torques on the joints, N m.
    """

    musculotendon_length_m: torch.Tensor
    musculotendon_velocity_mps: torch.Tensor
    fiber_length_m: torch.Tensor
    fiber_velocity_mps: torch.Tensor
    tendon_force_N: torch.Tensor
    joint_torque_Nm: torch.Tensor


@dataclass(frozen=True)
class Trajectory:
    """A recorded rollout, time-major: every tensor is (T + 1, batch, ...), sample 0 the start.

    Attributes:
        time_s: (T + 1,) time, s.
        q, qd: joint angles (rad) and velocities (rad/s), (T + 1, batch, 2).
        activation: (T + 1, batch, 9).
        fiber_length_m, tendon_force_N: (T + 1, batch, 9).
        hand_position_m, hand_velocity_mps: (T + 1, batch, 2).
        final_state: the state after the last step.
    """

    time_s: torch.Tensor
    q: torch.Tensor
    qd: torch.Tensor
    activation: torch.Tensor
    fiber_length_m: torch.Tensor
    tendon_force_N: torch.Tensor
    hand_position_m: torch.Tensor
    hand_velocity_mps: torch.Tensor
    final_state: ArmState


class Arm(nn.Module):
    """A differentiable 2-DOF, 9-muscle arm in the sagittal plane.

    Args:
        tendon: tendon model object (``RigidTendon()`` or ``CompliantTendon()``).
        integrator: integrator object (``SemiImplicitEuler()`` or ``RK4()``).
        dt: step, s (1 ms, the networks' step, by default).
        substeps: integrator steps per ``dt`` (>= 1); each takes ``dt / substeps`` with the
            excitation held constant.
        muscles: the muscle model (MoBL-ARMS 4.1 parameters, Thelen curves of the reduced
            OpenSim model by default).
        geometry: musculotendon lengths and moment arms (fitted to packaged data by default).
        kinematics: hand kinematics (fitted to packaged data by default).
        skeleton: rigid-body dynamics (fitted to packaged data by default).
    """

    def __init__(
        self,
        tendon=None,
        integrator: Integrator | None = None,
        dt: float = 1e-3,
        substeps: int = 1,
        muscles: ThelenMuscles | None = None,
        geometry: MuscleGeometry | None = None,
        kinematics: HandKinematics | None = None,
        skeleton: Skeleton | None = None,
    ) -> None:
        super().__init__()
        if not (dt > 0):
            raise ValueError(f"dt must be positive (s), got {dt!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.tendon = RigidTendon() if tendon is None else tendon
        self.integrator = SemiImplicitEuler() if integrator is None else integrator
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.muscles = ThelenMuscles() if muscles is None else muscles
        self.geometry = MuscleGeometry() if geometry is None else geometry
        self.kinematics = HandKinematics() if kinematics is None else kinematics
        self.skeleton = Skeleton() if skeleton is None else skeleton
        self._compiled = None
        if tuple(self.geometry.muscle_names) != tuple(self.muscles.names):
            raise ValueError(
                f"geometry muscles {tuple(self.geometry.muscle_names)} do not match "
                f"muscle model {tuple(self.muscles.names)}"
            )

    @property
    def n_muscles(self) -> int:
        return len(self.muscles.names)

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(self.muscles.names)

    # ------------------------------------------------------------------ compilation
    def compile(
        self,
        chunk_steps: int = 1,
        cpp_wrapper: bool = False,
        layout: str = "batch-first",
        **compile_options,
    ) -> Arm:
        """Use a ``torch.compile``'d step for ``rollout(..., record=False)``.

        The step (or ``chunk_steps`` consecutive steps, unrolled) is compiled by TorchInductor
        on first use, per batch size and dtype; that takes tens of seconds on a laptop CPU and
        then removes most of eager mode's per-operation overhead. If compilation fails (no C++
        compiler, unsupported backend) the arm falls back to eager mode with a warning.
        Recorded rollouts always run eagerly.

        Args:
            chunk_steps: steps per compiled call (>= 1); more amortizes the call overhead at
                small batch, at the price of a longer compilation.
            cpp_wrapper: have Inductor wrap its kernels in compiled C++ instead of Python. The
                kernels, and so the numbers, are the same; the per-call overhead falls, which
                roughly halves the time of a batch-1 rollout (docs/performance.md), and the
                first compilation takes longer.
            layout: ``"batch-first"`` compiles the arm's own step; ``"batch-last"`` compiles
                the same step computed on (features, batch) tensors (``plant/_batch_last.py``),
                whose CPU kernels run along the batch: several times faster at large batch, equal
                to the batch-first step to rounding. It needs the rigid tendon and the
                semi-implicit Euler integrator.
            compile_options: passed to ``torch.compile`` (e.g. ``mode="max-autotune"``); an
                ``options`` dict is merged with ``cpp_wrapper``.

        Returns:
            self.
        """
        if int(chunk_steps) != chunk_steps or chunk_steps < 1:
            raise ValueError(f"chunk_steps must be an integer >= 1, got {chunk_steps!r}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        if layout == "batch-last" and not _batch_last.supports(self):
            raise ValueError(
                "layout='batch-last' needs the rigid tendon and the semi-implicit Euler "
                f"integrator, got {type(self.tendon).__name__} and "
                f"{type(self.integrator).__name__}"
            )
        K = int(chunk_steps)
        if cpp_wrapper:
            compile_options["options"] = {**compile_options.get("options", {}), "cpp_wrapper": True}

        if layout == "batch-first":

            def chunk(q, qd, a, l_m, u):
                s = ArmState(q, qd, a, l_m)
                for k in range(K):
                    s = self._step(s, u[k])[0]
                return s.q, s.qd, s.activation, s.fiber_length

        else:  # (2, B), (2, B), (M, B) state and (K, M, B) excitations

            def chunk(q, qd, a, l_m, u):
                for k in range(K):
                    q, qd, a = _batch_last.step(self, q, qd, a, u[k])
                return q, qd, a, l_m

        fast = torch.compile(chunk, dynamic=False, **compile_options)
        self._compiled = _Compiled(K, layout, fast, chunk)
        return self

    @contextlib.contextmanager
    def eager(self):
        """Context in which ``rollout`` runs eagerly even if the arm is compiled.

        For one-off rollouts of a new batch size (each would trigger a compilation).
        """
        saved, self._compiled = self._compiled, None
        try:
            yield self
        finally:
            self._compiled = saved

    def _compiled_rollout(self, state: ArmState, u: torch.Tensor) -> ArmState:
        c = self._compiled
        K, fast = c.chunk_steps, c.fast
        T = u.shape[0]
        s = (state.q, state.qd, state.activation, state.fiber_length)
        last = c.layout == "batch-last"
        if last:  # to (features, batch), and the excitations to (T, M, B)
            s = (*(x.T.contiguous() for x in s[:3]), s[3])
            u_run = u.transpose(1, 2).contiguous()
        else:
            u_run = u
        t = 0
        while t + K <= T:
            try:
                s = fast(*s, u_run[t : t + K])
            except Exception as exc:  # noqa: BLE001 - any compiler failure falls back
                import warnings

                warnings.warn(f"torch.compile failed ({exc!r}); running eagerly", stacklevel=2)
                self._compiled = dataclasses.replace(c, fast=c.eager)
                fast = c.eager
                continue
            t += K
        if last:
            s = (*(x.T.contiguous() for x in s[:3]), s[3])
        state = ArmState(*s)
        for k in range(t, T):  # the remainder, eagerly
            state = self._step(state, u[k])[0]
        return state

    # ------------------------------------------------------------------ states
    def rest_state(
        self,
        q: torch.Tensor,
        activation: torch.Tensor | float,
        qd: torch.Tensor | None = None,
    ) -> ArmState:
        """A state at joint angles ``q`` with the fibres at their initial lengths.

        Args:
            q: (batch, 2) joint angles, rad.
            activation: (batch, 9) activations, or a float for every muscle.
            qd: (batch, 2) joint velocities, rad/s (zero by default).

        Returns:
            ArmState; for a compliant tendon the fibre lengths are at static equilibrium (as
            OpenSim's ``equilibrateMuscles`` at rest; a non-zero ``qd`` is not taken into account).
        """
        q = self._check(q, "q", 2)
        qd = torch.zeros_like(q) if qd is None else self._check(qd, "qd", 2, q.shape[0])
        if not torch.is_tensor(activation):
            a_min = float(self.muscles.minimum_activation.min())
            if not (a_min <= float(activation) <= 1.0):
                raise ValueError(f"activation must be in [{a_min}, 1], got {activation!r}")
            activation = torch.full(
                (q.shape[0], self.n_muscles), float(activation), dtype=q.dtype, device=q.device
            )
        activation = self._check(activation, "activation", self.n_muscles, q.shape[0])
        l_m = None
        if self.tendon.has_state:
            L, R = self.geometry.length_and_moment_arms(q)
            v_mt = -(R @ qd.unsqueeze(-1)).squeeze(-1)  # eq. (4)
            l_m = self.tendon.initial_fiber_length(self.muscles, activation, L, v_mt)
        return ArmState(q=q, qd=qd, activation=activation, fiber_length=l_m)

    @staticmethod
    def _check(x, name: str, width: int, batch: int | None = None) -> torch.Tensor:
        if not torch.is_tensor(x):
            raise ValueError(f"{name} must be a tensor of shape (batch, {width}), got {type(x)}")
        if x.ndim != 2 or x.shape[1] != width or (batch is not None and x.shape[0] != batch):
            want = f"({'batch' if batch is None else batch}, {width})"
            raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")
        if not torch.isfinite(x).all():
            raise ValueError(f"{name} contains non-finite values")
        return x

    # ------------------------------------------------------------------ dynamics
    def derivative(self, state: ArmState, u: torch.Tensor) -> tuple[ArmState, Observation]:
        """Time derivative of (q, qd, activation) under excitation ``u`` (batch, 9).

        The fibre-length entry of the returned derivative is None: a compliant fibre is advanced
        by its tendon object (see :meth:`step`), not by the mechanical integrator. The
        fibre velocity is in the observation.
        """
        q, qd, a = state.q, state.qd, state.activation
        # geometry: lengths and moment arms, eqs. (4)-(5)
        L_mt, R = self.geometry.length_and_moment_arms(q)
        v_mt = -(R @ qd.unsqueeze(-1)).squeeze(-1)  # eq. (4): L_dot = -R qd
        # activation dynamics, eq. (1)
        da = self.muscles.activation_rate(u, a)
        # muscle force, eqs. (2)-(3)
        mf: MuscleForces = self.tendon.forces(self.muscles, a, state.fiber_length, L_mt, v_mt)
        # joint torques, eq. (5)
        tau = (R.transpose(-1, -2) @ mf.tendon_force_N.unsqueeze(-1)).squeeze(-1)
        # skeleton dynamics, eq. (6)
        qdd = self.skeleton.acceleration(q, qd, tau)
        d = ArmState(q=qd, qd=qdd, activation=da, fiber_length=None)
        obs = Observation(
            L_mt, v_mt, mf.fiber_length_m, mf.fiber_velocity_mps, mf.tendon_force_N, tau
        )
        return d, obs

    def _step(self, state: ArmState, u: torch.Tensor) -> tuple[ArmState, Observation]:
        h = self.dt / self.substeps
        obs0 = None
        for _ in range(self.substeps):
            nxt, obs = self.integrator.step(lambda s: self.derivative(s, u), state, h)
            if self.tendon.has_state:
                # operator splitting: the stiff fibre ODE takes the tendon's own (linearly
                # implicit) update over the step, with a held at its start value and l_MT moving
                # along the chord from L(q_n) to L(q_n+1)
                L_next = self.geometry.length(nxt.q)
                L_now = obs.musculotendon_length_m
                l_m = self.tendon.advance_fiber_length(
                    self.muscles,
                    state.activation,
                    state.fiber_length,
                    L_now,
                    (L_next - L_now) / h,
                    h,
                )
                nxt = nxt.replace(fiber_length=l_m)
            state = nxt
            obs0 = obs if obs0 is None else obs0
        return state, obs0

    def step(self, state: ArmState, u: torch.Tensor) -> ArmState:
        """Advance by ``dt`` under excitations ``u`` (batch, 9) in [0, 1], held over the step.

        Recipe: geometry -> activation -> muscle force -> joint torques -> skeleton dynamics ->
        integration of (q, qd, a) by the integrator; then the compliant fibre lengths by the
        tendon's update over the same step.
        """
        return self._step(state, u)[0]

    def observe(self, state: ArmState) -> Observation:
        """Lengths, forces and torques at ``state`` (the excitation does not enter them)."""
        return self.derivative(state, state.activation)[1]

    def hand(self, state: ArmState) -> tuple[torch.Tensor, torch.Tensor]:
        """Hand position (batch, 2), m, and velocity (batch, 2), m/s."""
        p, J = self.kinematics.position_and_jacobian(state.q)
        return p, (J @ state.qd.unsqueeze(-1)).squeeze(-1)

    def rollout(self, state0: ArmState, u: torch.Tensor, record: bool = True):
        """Roll out a batch of excitation sequences.

        Args:
            state0: initial state, batch B.
            u: (T, B, 9) excitations in [0, 1], time-major; ``u[t]`` acts over [t dt, (t+1) dt).
            record: keep every sample (True) or only the final state (False, less memory).

        Returns:
            ``Trajectory`` with T + 1 samples when ``record``, else the final ``ArmState``.
        """
        if (
            not torch.is_tensor(u)
            or u.ndim != 3
            or u.shape[1:]
            != (
                state0.batch_size,
                self.n_muscles,
            )
        ):
            shape = tuple(u.shape) if torch.is_tensor(u) else type(u)
            raise ValueError(
                f"u must have shape (T, {state0.batch_size}, {self.n_muscles}), got {shape}"
            )
        if not torch.isfinite(u).all() or (u < 0).any() or (u > 1).any():
            bad = u[~(torch.isfinite(u) & (u >= 0) & (u <= 1))].flatten()[:3].tolist()
            raise ValueError(f"excitations must be finite and in [0, 1], got values like {bad}")
        state = state0
        if not record:
            if self._compiled is not None:
                return self._compiled_rollout(state, u)
            for t in range(u.shape[0]):
                state = self._step(state, u[t])[0]
            return state
        obs_list = []
        states = [state]
        for t in range(u.shape[0]):
            state, obs = self._step(state, u[t])
            obs_list.append(obs)
            states.append(state)
        obs_list.append(self.observe(state))
        q = torch.stack([s.q for s in states])
        qd = torch.stack([s.qd for s in states])
        p, J = self.kinematics.position_and_jacobian(q)
        T = u.shape[0]
        return Trajectory(
            time_s=torch.arange(T + 1, dtype=u.dtype, device=u.device) * self.dt,
            q=q,
            qd=qd,
            activation=torch.stack([s.activation for s in states]),
            fiber_length_m=torch.stack([o.fiber_length_m for o in obs_list]),
            tendon_force_N=torch.stack([o.tendon_force_N for o in obs_list]),
            hand_position_m=p,
            hand_velocity_mps=(J @ qd.unsqueeze(-1)).squeeze(-1),
            final_state=state,
        )
