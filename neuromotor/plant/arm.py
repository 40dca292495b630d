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
from .compile_cache import use_persistent_cache
from .geometry import MuscleGeometry
from .integrators import Integrator, SemiImplicitEuler
from .kinematics import HandKinematics
from .muscle import MuscleForces, RigidTendon, ThelenMuscles
from .skeleton import Skeleton

__all__ = ["Arm", "ArmState", "Observation", "Trajectory", "LAYOUTS", "fast_compile_options"]

LAYOUTS = ("batch-first", "batch-last")
"""Tensor layouts of the compiled rollout (`Arm.compile`)."""


def _input_guards_only(entries) -> list[bool]:
    """Dynamo guard filter of the compiled chunk: keep the guards on its tensor arguments (shape,
    dtype, device, grad mode and other global state), drop those on the arm and its modules.

    The arm's constants are float64 buffers read as they are at each call, so checking dozens of
    them before every call (about as long as a step of a large batch) buys nothing; a change of
    dtype or device shows in the arguments.
    """
    return [not (e.is_global or e.name == "self" or e.name.startswith("self.")) for e in entries]


def fast_compile_options(batch_size: int, requires_grad: bool = False) -> dict:
    """The measured fastest ``Arm.compile`` options for rollouts of ``batch_size`` (rigid tendon).

    From ``benchmarks/plant_throughput.py`` and ``benchmarks/compile_time.py`` on a 2-core
    x86-64 CPU, one thread (docs/performance.md): without gradients the batch-last layout wins
    from a few dozen samples on (node perturbation's 520 episodes, the 400-candidate search)
    and one step per compiled call is enough there (the call overhead is small beside the
    step, and a one-step graph compiles in tens of seconds cold, seconds warm); below that,
    10 steps per call, batch-first. With gradients at small batch (BPTT's 8 episodes) one
    batch-first step per call: a 10-step chunk with its backward took more than five minutes
    of CPU to compile cold.

    Args:
        batch_size: samples per rollout.
        requires_grad: whether the rollouts are differentiated (BPTT).

    Returns:
        keyword arguments of :meth:`Arm.compile`.
    """
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    if requires_grad and batch_size < 64:
        return {"chunk_steps": 1, "layout": "batch-first"}
    if batch_size < Arm.EAGER_BATCH_LAST_MIN:
        return {"chunk_steps": 10, "layout": "batch-first"}
    return {"chunk_steps": 1, "layout": "batch-last"}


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
    return torch.add(x, d, alpha=h)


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
            q=torch.add(self.q, d.q, alpha=h),
            qd=torch.add(self.qd, d.qd, alpha=h),
            activation=torch.add(self.activation, d.activation, alpha=h),
            fiber_length=_axpy(self.fiber_length, d.fiber_length, h),
        )

    def replace(self, **changes) -> ArmState:
        """A copy with some fields replaced."""
        if not changes.keys() <= _STATE_FIELDS:
            return dataclasses.replace(self, **changes)  # raises on the unknown field
        get = changes.get
        return ArmState(
            get("q", self.q),
            get("qd", self.qd),
            get("activation", self.activation),
            get("fiber_length", self.fiber_length),
        )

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


_STATE_FIELDS = frozenset(("q", "qd", "activation", "fiber_length"))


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


def _fields(s: ArmState) -> tuple:
    return s.q, s.qd, s.activation, s.fiber_length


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

    EAGER_BATCH_LAST_MIN = 16
    """Batch size from which the eager record-free rollout runs batch-last (measured:
    docs/performance.md); below it the batch-first step has fewer operations."""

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
        on first use, per batch size and dtype; that takes tens of seconds on a laptop CPU the
        first time and then removes most of eager mode's per-operation overhead. The compiled
        kernels are kept in a folder that outlives the process (``plant/compile_cache.py``:
        ``~/.cache/neuromotor/inductor`` by default), so a later process compiles the same
        step in seconds. If compilation fails (no C++ compiler, unsupported backend) the arm
        falls back to eager mode with a one-line warning. Recorded rollouts always run eagerly.
        :func:`fast_compile_options` gives the measured fastest options for a batch size.

        Args:
            chunk_steps: steps per compiled call (>= 1); more amortizes the call overhead at
                small batch, at the price of a longer compilation.
            cpp_wrapper: have Inductor wrap its kernels in compiled C++ instead of Python. The
                kernels, and so the numbers, are the same; the per-call overhead falls, which
                roughly halves the time of a batch-1 rollout (docs/performance.md), and the
                first compilation takes longer.
            layout: ``"batch-first"`` compiles the arm's step on (batch, features) tensors;
                ``"batch-last"`` compiles the same step, the same code, on (features, batch)
                tensors (``plant/_batch_last.py``), whose CPU kernels run along the batch:
                several times faster at large batch, equal to the batch-first step to
                rounding. It needs the library's own muscle, geometry and skeleton classes.
            compile_options: passed to ``torch.compile`` (e.g. ``mode="max-autotune"``); an
                ``options`` dict is merged with ``cpp_wrapper`` and a ``guard_filter_fn`` that
                keeps dynamo's guards on the step's tensor arguments only (so that a call does
                not check every buffer of the arm first). The compiled step therefore reads the
                arm's modules as they are, but does not notice a change of their structure
                (another tendon, integrator or number of sub-steps): call ``compile`` again
                after such a change.

        Returns:
            self.
        """
        if int(chunk_steps) != chunk_steps or chunk_steps < 1:
            raise ValueError(f"chunk_steps must be an integer >= 1, got {chunk_steps!r}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        if layout == "batch-last" and not _batch_last.supports(self):
            raise ValueError(
                "layout='batch-last' needs the library's RigidTendon or CompliantTendon and its "
                "own ThelenMuscles, MuscleGeometry and Skeleton classes, got "
                + ", ".join(
                    type(m).__name__
                    for m in (self.tendon, self.muscles, self.geometry, self.skeleton)
                )
            )
        K = int(chunk_steps)
        use_persistent_cache()  # compiled kernels outlive the process (plant/compile_cache.py)
        if cpp_wrapper:
            compile_options["options"] = {**compile_options.get("options", {}), "cpp_wrapper": True}

        last = layout == "batch-last"

        def chunk(q, qd, a, l_m, u):  # batch-last: (2, B), (2, B), (M, B), (M, B), (K, M, B)
            s = ArmState(q, qd, a, l_m)
            for k in range(K):
                s = self._step(s, u[k], last)[0]
            return s.q, s.qd, s.activation, s.fiber_length

        options = compile_options.setdefault("options", {})
        options.setdefault("guard_filter_fn", _input_guards_only)
        fast = torch.compile(chunk, dynamic=False, **compile_options)
        self._compiled = _Compiled(K, layout, fast, chunk)
        return self

    def _batch_last_rollout(self, state: ArmState, u: torch.Tensor) -> ArmState:
        """The eager record-free rollout on (features, batch) tensors (the same step)."""
        s = ArmState(*(None if x is None else x.T.contiguous() for x in _fields(state)))
        u_t = u.transpose(1, 2).contiguous()
        for t in range(u.shape[0]):
            s = self._step(s, u_t[t], True)[0]
        return ArmState(*(None if x is None else x.T.contiguous() for x in _fields(s)))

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
            s = tuple(None if x is None else x.T.contiguous() for x in s)
            u_run = u.transpose(1, 2).contiguous()
        else:
            u_run = u
        t = 0
        while t + K <= T:
            try:
                s = fast(*s, u_run[t : t + K])
            except Exception as exc:  # noqa: BLE001 - any compiler failure falls back
                import warnings

                first = (str(exc).strip().splitlines() or [""])[0][:200]
                warnings.warn(
                    f"torch.compile failed ({type(exc).__name__}: {first}); running eagerly",
                    stacklevel=2,
                )
                self._compiled = dataclasses.replace(c, fast=c.eager)
                fast = c.eager
                continue
            t += K
        if last:
            s = tuple(None if x is None else x.T.contiguous() for x in s)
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
        return self._derivative(state, u)

    def _derivative(
        self, state: ArmState, u: torch.Tensor, batch_last: bool = False
    ) -> tuple[ArmState, Observation]:
        """`derivative` in either layout: (batch, features) tensors, or (features, batch) ones
        with ``batch_last`` (the compiled batch-last step); the same code for both."""
        q, qd, a = state.q, state.qd, state.activation
        muscles = _batch_last.LaneMuscles(self.muscles) if batch_last else self.muscles
        # geometry: lengths and moment arms R = -dL/dq, eqs. (4)-(5)
        L_mt, dL1, dL2 = self.geometry._lengths_and_gradient(q, batch_last)
        if batch_last:  # dL (2, M, B)
            dL = torch.stack([dL1, dL2])
            v_mt = (dL * qd.unsqueeze(1)).sum(0)  # eq. (4): L_dot = -R qd
        else:  # dL (B, 2, M)
            dL = torch.stack([dL1, dL2], 1)
            v_mt = (dL * qd.unsqueeze(-1)).sum(1)
        # activation dynamics, eq. (1)
        da = muscles.activation_rate(u, a)
        # muscle force, eqs. (2)-(3)
        mf: MuscleForces = self.tendon.forces(muscles, a, state.fiber_length, L_mt, v_mt)
        F = mf.tendon_force_N
        # joint torques, eq. (5): tau = R^T F
        if batch_last:
            tau = -(dL * F.unsqueeze(0)).sum(1)
        else:
            tau = -(dL * F.unsqueeze(1)).sum(-1)
        # skeleton dynamics, eq. (6)
        qdd = self.skeleton._acceleration(q, qd, tau, batch_last)
        d = ArmState(q=qd, qd=qdd, activation=da, fiber_length=None)
        obs = Observation(L_mt, v_mt, mf.fiber_length_m, mf.fiber_velocity_mps, F, tau)
        return d, obs

    def _step(
        self, state: ArmState, u: torch.Tensor, batch_last: bool = False
    ) -> tuple[ArmState, Observation]:
        h = self.dt / self.substeps
        obs0 = None
        for _ in range(self.substeps):
            nxt, obs = self.integrator.step(lambda s: self._derivative(s, u, batch_last), state, h)
            if self.tendon.has_state:
                # operator splitting: the stiff fibre ODE takes the tendon's own (linearly
                # implicit) update over the step, with a held at its start value and l_MT moving
                # along the chord from L(q_n) to L(q_n+1)
                muscles = _batch_last.LaneMuscles(self.muscles) if batch_last else self.muscles
                L_next = self.geometry._lengths_and_gradient(nxt.q, batch_last)[0]
                L_now = obs.musculotendon_length_m
                l_m = self.tendon.advance_fiber_length(
                    muscles,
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
            if state.batch_size >= self.EAGER_BATCH_LAST_MIN and _batch_last.supports(self):
                return self._batch_last_rollout(state, u)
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
