"""The arm's step under external joint torques, eager or compiled: the physics of the envs.

The plant's ``Arm`` steps under muscle excitations alone. An environment also pushes on the arm
(a force field at the hand, a step load), so its step adds an external joint torque ``tau_ext``
to the muscles' ``R^T F`` before the skeleton's eq. (6):

    M(q) qdd + C(q, qd) qd + G(q) = R(q)^T F + tau_passive + tau_ext.

:func:`forced_derivative` is ``Arm._derivative`` with that one term added; it calls the arm's
own geometry, muscle, tendon and skeleton code (both layouts, as ``Arm._step`` does) and its
integrator object, and with ``tau_ext = 0`` it equals ``Arm.step`` bit for bit (tested).
:class:`ForcedStepper` advances ``n`` plant steps of ``arm.dt`` under one action and one
``tau_ext`` held over them (a zero-order hold), eagerly or through one ``torch.compile``'d chunk
(the fast path of the plant, ``Arm.compile``, with the same guard filter and kernel cache).
"""

from __future__ import annotations

import warnings

import torch

from ..plant import _basis, _batch_last
from ..plant.arm import Arm, ArmState, _input_guards_only
from ..plant.compile_cache import use_persistent_cache
from .tasks import step_cost

__all__ = ["forced_derivative", "forced_step", "ForcedStepper", "joint_torque_of_hand_force"]


def joint_torque_of_hand_force(J: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
    """Joint torques of a force at the hand, ``tau = J^T F`` (virtual work).

    Args:
        J: (batch, 2, 2) hand Jacobian ``dp_i / dq_j``, m/rad.
        F: (batch, 2) force on the hand in the task frame, N.

    Returns:
        (batch, 2) joint torques, N m.
    """
    return (J.transpose(-1, -2) @ F.unsqueeze(-1)).squeeze(-1)


def forced_derivative(
    arm: Arm,
    state: ArmState,
    u: torch.Tensor,
    tau_ext: torch.Tensor,
    batch_last: bool = False,
    geometry: tuple | None = None,
):
    """Time derivative of (q, qd, activation) under excitations ``u`` and torques ``tau_ext``.

    The recipe of ``Arm._derivative``: geometry (eqs. 4-5) -> activation (eq. 1) -> muscle force
    (eqs. 2-3) -> joint torques (eq. 5) plus ``tau_ext`` -> skeleton (eq. 6).

    Args:
        arm: the plant.
        state: the arm's state, (batch, ...) tensors ((..., batch) with ``batch_last``).
        u: (batch, 9) excitations in [0, 1].
        tau_ext: (batch, 2) external joint torques, N m.
        batch_last: the layout of every tensor.
        geometry: ``arm.geometry._lengths_and_gradient(state.q)`` if already computed.

    Returns:
        (derivative ``ArmState``, the step's musculotendon lengths (batch, 9), m).
    """
    q, qd, a = state.q, state.qd, state.activation
    muscles = _batch_last.LaneMuscles(arm.muscles) if batch_last else arm.muscles
    if geometry is None:
        geometry = arm.geometry._lengths_and_gradient(q, batch_last)
    L_mt, dL1, dL2 = geometry  # R = -dL/dq
    if batch_last:
        dL = torch.stack([dL1, dL2])
        v_mt = (dL * qd.unsqueeze(1)).sum(0)  # eq. (4)
    else:
        dL = torch.stack([dL1, dL2], 1)
        v_mt = (dL * qd.unsqueeze(-1)).sum(1)
    da = muscles.activation_rate(u, a)  # eq. (1)
    F = arm.tendon.forces(muscles, a, state.fiber_length, L_mt, v_mt).tendon_force_N  # (2)-(3)
    if batch_last:
        tau = -(dL * F.unsqueeze(0)).sum(1)  # eq. (5)
    else:
        tau = -(dL * F.unsqueeze(1)).sum(-1)
    qdd = arm.skeleton._acceleration(q, qd, tau + tau_ext, batch_last)  # eq. (6) + tau_ext
    return ArmState(q=qd, qd=qdd, activation=da, fiber_length=None), L_mt


def forced_step(
    arm: Arm,
    state: ArmState,
    u: torch.Tensor,
    tau_ext: torch.Tensor,
    batch_last: bool = False,
    geometry: tuple | None = None,
) -> ArmState:
    """One plant step of ``arm.dt`` (its sub-steps, its integrator, its tendon's fibre update)
    with ``u`` and ``tau_ext`` held; ``Arm.step`` when ``tau_ext`` is zero. ``geometry``, the
    musculotendon geometry at ``state`` if already known, spares its evaluation there."""
    h = arm.dt / arm.substeps
    for _ in range(arm.substeps):
        start = state

        def f(s, start=start, known=geometry):
            return forced_derivative(arm, s, u, tau_ext, batch_last, known if s is start else None)

        nxt, L_now = arm.integrator.step(f, state, h)
        if arm.tendon.has_state:  # the compliant fibre: the tendon's own update, as Arm._step
            muscles = _batch_last.LaneMuscles(arm.muscles) if batch_last else arm.muscles
            L_next = arm.geometry._lengths_and_gradient(nxt.q, batch_last)[0]
            l_m = arm.tendon.advance_fiber_length(
                muscles, state.activation, state.fiber_length, L_now, (L_next - L_now) / h, h
            )
            nxt = nxt.replace(fiber_length=l_m)
        state, geometry = nxt, None
    return state


def hand_batch_last(kinematics, q: torch.Tensor):
    """Hand position and Jacobian columns on batch-last tensors (the kinematics' own fitted
    polynomial through the plant's evaluator, ``_basis.powers`` / ``_basis.contract``).

    Args:
        kinematics: the arm's ``HandKinematics``.
        q: (2, batch) joint angles, rad.

    Returns:
        p (2, batch), m; dp/dq_1 and dp/dq_2, each (2, batch), m/rad.
    """
    basis, C = kinematics._basis, kinematics.hand_coef_monomial.to(q.dtype)
    s1 = (q[0] - basis.center_rad[0]) / basis.half_width_rad[0]
    s2 = (q[1] - basis.center_rad[1]) / basis.half_width_rad[1]
    P1, dP1 = _basis.powers(s1, C.shape[0] - 1, batch_last=True)
    P2, dP2 = _basis.powers(s2, C.shape[1] - 1, batch_last=True)
    p, d1, d2 = _basis.contract(P1, dP1, P2, dP2, C, batch_last=True)
    return p, d1 / basis.half_width_rad[0], d2 / basis.half_width_rad[1]


def _fields(s: ArmState) -> tuple:
    return s.q, s.qd, s.activation, s.fiber_length


def _t(x):
    return None if x is None else x.T.contiguous()


class ForcedStepper:
    """One control step of an env: external torques, ``n_steps`` plant steps, the senses.

    A call takes the state, the action and the external loads and returns the new state with
    what is sensed at it::

        F = g (B v) + F_load                 (field at the hand, eq. F = B v, and a hand load)
        tau_ext = J(q)^T F + tau_load        (held over the control step)
        n_steps x forced_step(arm, ., u, tau_ext)
        G = geometry(q'), p, J = kinematics(q'), v = J qd', s = sense(arm, q', qd', G)
        cost = tasks.step_cost(p, v, u, goal, weights)

    eagerly, or as one ``torch.compile``'d function (TorchInductor; the kernels cached between
    processes as the arm's, ``Arm.compile``'s guard filter), which removes eager mode's
    per-operation overhead from the plant steps and the senses alike.

    Args:
        arm: the plant (its ``dt`` is the plant step).
        n_steps: plant steps per call (the env's control step over ``arm.dt``).
        sense: ``sense(arm, q, qd) -> (batch, n)`` proprioception.
        compile: compile the call (per batch size; a failure falls back to eager, one warning).
        layout: the plant steps' layout, ``"batch-first"`` or ``"batch-last"`` (transposed once
            per call, inside the compiled function); None picks batch-last from
            ``Arm.EAGER_BATCH_LAST_MIN`` samples on.
    """

    def __init__(
        self, arm: Arm, n_steps: int, sense, compile: bool = False, layout: str | None = None
    ):
        if int(n_steps) != n_steps or n_steps < 1:
            raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
        if layout not in (None, "batch-first", "batch-last"):
            raise ValueError(f"layout must be None, 'batch-first' or 'batch-last', got {layout!r}")
        if layout == "batch-last" and not _batch_last.supports(arm):
            raise ValueError("layout='batch-last' needs the library's own plant classes")
        self.arm, self.n_steps, self.layout, self.sense = arm, int(n_steps), layout, sense
        self._fns = {}
        self.compiled = bool(compile)
        self.use_compiled = True  # False: the eager function even if compiled (ArmEnv.eager)
        if compile:
            use_persistent_cache()

    def _function(self, last: bool):
        arm, n, sense = self.arm, self.n_steps, self.sense

        def transition(q, qd, a, l_m, u, v, J, B, gain, hand_load, joint_load, goal, weights, G):
            F = gain * (v @ B.T) + hand_load  # the field F = B v (gain 0 or 1), a hand load
            tau_ext = joint_torque_of_hand_force(J, F) + joint_load
            s = ArmState(q, qd, a, l_m)
            if last:  # the plant steps, the hand and the senses on (features, batch) tensors
                s, u_s, tau_ext = ArmState(*(_t(x) for x in _fields(s))), _t(u), _t(tau_ext)
            else:
                u_s = u
            for i in range(n):  # the start's geometry is known: the last call's end
                s = forced_step(arm, s, u_s, tau_ext, last, G if i == 0 else None)
            G = arm.geometry._lengths_and_gradient(s.q, last)
            prop = sense(arm, s.q, s.qd, batch_last=last, geometry=G)
            if last:
                p, J1, J2 = hand_batch_last(arm.kinematics, s.q)
                v = J1 * s.qd[:1] + J2 * s.qd[1:]  # v = J qd
                J = torch.stack([J1.T, J2.T], -1)  # (batch, 2, 2): J[b, i, j] = dp_i / dq_j
                s, p, v, prop = ArmState(*(_t(x) for x in _fields(s))), _t(p), _t(v), _t(prop)
            else:
                p, J = arm.kinematics.position_and_jacobian(s.q)
                v = (J @ s.qd.unsqueeze(-1)).squeeze(-1)
            cost = step_cost(p, v, u, goal, weights)
            return (*_fields(s), p, v, J, prop, cost, G)

        return transition

    def _runner(self, last: bool):
        if last not in self._fns:
            fn = self._function(last)
            fast = fn
            if self.compiled:
                fast = torch.compile(
                    fn, dynamic=False, options={"guard_filter_fn": _input_guards_only}
                )
            self._fns[last] = (fast, fn)
        return self._fns[last]

    def batch_last(self, batch: int) -> bool:
        """Whether a call on ``batch`` samples runs batch-last."""
        if self.layout is None:
            return batch >= Arm.EAGER_BATCH_LAST_MIN and _batch_last.supports(self.arm)
        return self.layout == "batch-last"

    def geometry(self, q: torch.Tensor) -> tuple:
        """The musculotendon geometry at ``q`` (batch, 2) in the layout of a call on its batch:
        the ``G`` of the first call of an episode."""
        last = self.batch_last(q.shape[0])
        return self.arm.geometry._lengths_and_gradient(q.T.contiguous() if last else q, last)

    def __call__(self, state: ArmState, u, v, J, B, gain, hand_load, joint_load, goal, weights, G):
        """Advance ``state`` (batch B') by ``n_steps * arm.dt``.

        Args:
            state: the arm's state.
            u: (B', 9) excitations, held.
            v: (B', 2) hand velocity at ``state``, m/s.
            J: (B', 2, 2) hand Jacobian at ``state``, m/rad.
            B: (2, 2) field matrix, N s/m.
            gain: (B', 1) 1 where the field acts, else 0.
            hand_load: (B', 2) force at the hand, N.
            joint_load: (B', 2) torque at the joints, N m.
            goal: (B', 2) the step's goal, m.
            weights: (3,) the step's cost weights (``tasks.Schedule``).
            G: the musculotendon geometry at ``state`` (:meth:`geometry`, or the last call's).

        Returns:
            (new ArmState, p (B', 2), v (B', 2), J (B', 2, 2), proprioception (B', n),
            the step's cost (B',) by ``tasks.step_cost``, the geometry at the new state).
        """
        last = self.batch_last(state.batch_size)
        fast, eager = self._runner(last)
        fast = fast if self.use_compiled else eager
        args = (*_fields(state), u, v, J, B, gain, hand_load, joint_load, goal, weights, G)
        try:
            out = fast(*args)
        except Exception as exc:  # noqa: BLE001 - any compiler failure falls back
            if fast is eager:
                raise
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            warnings.warn(
                f"torch.compile failed ({type(exc).__name__}: {first}); running eagerly",
                stacklevel=2,
            )
            self._fns[last] = (eager, eager)
            out = eager(*args)
        return (ArmState(*out[:4]), *out[4:])
