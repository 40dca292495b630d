"""One reach, as three separable stages: prepare -> execute -> simulate (batched).

``prepare`` runs the preparation network on the task input and returns ``x_e(0) = x_p(t1)``;
``execute`` runs the autonomous execution network from ``x_e(0)`` and returns the excitations;
``simulate`` drives the arm with them from the start state. ``Reacher`` bundles a task, an
execution network and an arm, and scores initial states directly (the entry point of CMA-ES and
of the execution-floor study), or prepares them from a preparation network (node perturbation,
BPTT).

A task with trajectory costs (``CenterOutTask.trajectory``) is scored from a record-free
rollout that keeps the arm's state every ``sample_every_steps`` steps
(``plant.sampled.rollout_sampled``) and the excitations of every step; a task without them takes
the final-state rollout alone, exactly as before the costs existed.

Time-major stacks ``(time, batch, ...)`` throughout; everything is differentiable.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .networks import EXECUTION_STEPS
from .plant.arm import Arm, ArmState, Trajectory
from .plant.sampled import rollout_sampled, sample_steps
from .task import CenterOutTask

__all__ = ["prepare", "execute", "simulate", "Reacher", "Reach", "Outcome", "TrajectoryTerms"]


def prepare(
    prep_net: nn.Module, u: torch.Tensor, noise: torch.Tensor | None = None
) -> torch.Tensor:
    """Preparation stage: ``x_e(0) = x_p(t1)``, eqs. (7)/(12).

    Args:
        prep_net: a ``PreparationRNN`` (or ``OneRNN``).
        u: (batch, M) preparation input (``CenterOutTask.input``).
        noise: (steps, batch, N) node noise, or None for a noise-free preparation.

    Returns:
        x_e0: (batch, N) initial state of the execution network.
    """
    return prep_net.final_state(u, noise)


def execute(exec_net: nn.Module, x_e0: torch.Tensor, steps: int = EXECUTION_STEPS) -> torch.Tensor:
    """Execution stage: excitations ``z`` (steps, batch, 9) in [0, 1] from ``x_e0`` (batch, N)."""
    return exec_net.excitations(x_e0, steps)


def simulate(
    arm: Arm, z: torch.Tensor, start_state: ArmState, record: bool = True
) -> Trajectory | ArmState:
    """Plant stage: the arm driven by ``z`` (T, batch, 9), ``z[k]`` held over step k.

    Returns:
        ``Trajectory`` of T + 1 samples when ``record``, else the final ``ArmState``.
    """
    return arm.rollout(start_state, z, record=record)


@dataclass(frozen=True)
class Reach:
    """A recorded reach (time-major).

    Attributes:
        x_e: (steps + 1, batch, N) execution-network potentials, ``x_e[0] = x_e(0)``.
        z: (steps, batch, 9) excitations.
        trajectory: the arm's ``Trajectory`` (steps + 1 samples).
    """

    x_e: torch.Tensor
    z: torch.Tensor
    trajectory: Trajectory


@dataclass(frozen=True)
class Outcome:
    """How a batch of reaches is scored: the task's loss and the final hand.

    Attributes:
        loss: (batch,) the task's loss, m^2 (eq. 32 for the paper's task).
        error_mm: (batch,) final distance to the targets, mm.
        hand_pos: (batch, 2) final hand position, m.
        hand_vel: (batch, 2) final hand velocity, m/s.
        trajectory_loss: (batch,) the trajectory terms included in ``loss``, m^2, or None
            when the task has none (eq. (32) alone).
    """

    loss: torch.Tensor
    error_mm: torch.Tensor
    hand_pos: torch.Tensor
    hand_vel: torch.Tensor
    trajectory_loss: torch.Tensor | None = None


@dataclass(frozen=True)
class TrajectoryTerms:
    """What a task with trajectory costs scores, from one sampled rollout.

    Attributes:
        hand_pos: (batch, 2) final hand position, m.
        hand_vel: (batch, 2) final hand velocity, m/s.
        residuals: (batch, R) the tracking and jerk residuals, m
            (``TrajectoryCost.residuals``).
        effort: (batch,) the weighted effort term, m^2.
    """

    hand_pos: torch.Tensor
    hand_vel: torch.Tensor
    residuals: torch.Tensor
    effort: torch.Tensor

    @property
    def trajectory_loss(self) -> torch.Tensor:
        """(batch,) the trajectory terms, m^2: ``sum residuals^2 + effort``."""
        return (self.residuals**2).sum(-1) + self.effort


class Reacher(nn.Module):
    """A task, a fixed execution network and an arm: initial states in, reaches and losses out.

    The arm starts every reach at rest at the task's start posture S with every activation at
    ``task.baseline_activation`` (see ``neuromotor.task``), in the dtype of the execution network.

    Args:
        task: the center-out task (start posture, loss eq. (32)).
        exec_net: an ``ExecutionRNN`` or ``OneRNN`` (its execution stage).
        arm: the plant; its step must equal the networks' dt.
        execution_steps: number of execution steps (270: t2 = 0.27 s).
    """

    def __init__(
        self,
        task: CenterOutTask,
        exec_net: nn.Module,
        arm: Arm,
        execution_steps: int = EXECUTION_STEPS,
    ) -> None:
        super().__init__()
        if not isinstance(task, CenterOutTask):
            raise ValueError(f"task must be a CenterOutTask, got {type(task).__name__}")
        if task.kinematics is not arm.kinematics:
            raise ValueError(
                "task.kinematics must be arm.kinematics: p_S, the targets and the final hand "
                "position must come from the same kinematics"
            )
        if abs(arm.dt - exec_net.dt_s) > 1e-12:
            raise ValueError(
                f"arm.dt = {arm.dt} s must equal the network's dt_s = {exec_net.dt_s} s"
            )
        if exec_net.n_outputs != arm.n_muscles:
            raise ValueError(
                f"execution network has {exec_net.n_outputs} outputs, the arm "
                f"{arm.n_muscles} muscles"
            )
        if isinstance(execution_steps, bool) or int(execution_steps) != execution_steps:
            raise ValueError(f"execution_steps must be a positive integer, got {execution_steps!r}")
        if execution_steps < 1:
            raise ValueError(f"execution_steps must be a positive integer, got {execution_steps!r}")
        if task.trajectory is not None:
            task.trajectory.check_execution(execution_steps * arm.dt)
        self.task = task
        self.exec_net = exec_net
        self.arm = arm
        self.execution_steps = int(execution_steps)
        self._start_cache: dict = {}

    def _ref(self) -> torch.Tensor:
        return next(self.exec_net.buffers())

    def start_state(self, batch_size: int) -> ArmState:
        """The arm at rest at S with the baseline activation, batch ``batch_size``."""
        ref = self._ref()
        key = (ref.dtype, ref.device)
        if key not in self._start_cache:
            q = self.task.start_posture(dtype=ref.dtype, device=ref.device).unsqueeze(0)
            with torch.no_grad():
                s = self.arm.rest_state(q, self.task.baseline_activation)
            self._start_cache = {key: s}  # the cache holds one dtype/device at a time
        s = self._start_cache[key]
        rep = lambda t: None if t is None else t.expand(batch_size, -1).clone()  # noqa: E731
        return ArmState(rep(s.q), rep(s.qd), rep(s.activation), rep(s.fiber_length))

    def final_state(self, x_e0: torch.Tensor) -> ArmState:
        """The arm's state at the end of execution from initial states x_e0 (batch, N)."""
        z = execute(self.exec_net, x_e0, self.execution_steps)
        return simulate(self.arm, z, self.start_state(x_e0.shape[0]), record=False)

    def final_hand(self, x_e0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Final hand position (batch, 2), m, and velocity (batch, 2), m/s, from x_e0 (batch, N)."""
        return self.arm.hand(self.final_state(x_e0))

    def outcome(self, x_e0: torch.Tensor, targets: torch.Tensor, fused: bool = False) -> Outcome:
        """Reaches from x_e0 (batch, N) to targets (batch, 2) m, scored by the task (one rollout).

        Every learner and search scores reaches through this method, so a task's loss is the
        same for node perturbation, BPTT, the floor and the generalization search. With
        trajectory costs the loss is eq. (32) plus ``task.trajectory_loss`` (one sampled
        rollout, ``trajectory_terms``).

        Args:
            x_e0: (batch, N) initial states of the execution network.
            targets: (batch, 2) targets, m.
            fused: differentiate the execution network and the plant with the fused adjoint
                of ``neuromotor.adjoint`` (the same loss; its gradient in a few hundred large
                operations instead of eager autograd's tens of thousands); for BPTT.
        """
        self._check_batch(x_e0, targets)
        if self.task.trajectory is not None:
            t = self.trajectory_terms(x_e0, targets, fused=fused)
            extra = t.trajectory_loss
            loss = self.task.loss(t.hand_pos, t.hand_vel, targets) + extra  # eq. (32) + costs
            err = self.task.final_error_mm(t.hand_pos, targets)
            return Outcome(loss, err, t.hand_pos, t.hand_vel, extra)
        if fused:
            p, v = self._final_hand_of(self._fused_reach(x_e0)[1])
        else:
            p, v = self.final_hand(x_e0)
        loss = self.task.loss(p, v, targets)  # eq. (32)
        return Outcome(loss, self.task.final_error_mm(p, targets), p, v)

    def trajectory_terms(
        self, x_e0: torch.Tensor, targets: torch.Tensor, fused: bool = False
    ) -> TrajectoryTerms:
        """The final hand and the trajectory terms of reaches from x_e0 (batch, N) to targets.

        One record-free rollout that keeps the arm's state every
        ``task.trajectory.sample_every_steps`` steps (``plant.sampled.rollout_sampled``) and the
        excitations of every step; differentiable (with ``fused``, by the fused adjoint of
        ``neuromotor.adjoint``, which keeps every state). Needs a task with trajectory costs.
        """
        cost = self.task.trajectory
        if cost is None:
            raise ValueError("trajectory_terms needs a task with trajectory costs (trajectory=...)")
        self._check_batch(x_e0, targets)
        start = self.start_state(x_e0.shape[0])
        every = None
        if fused:
            z, every = self._fused_reach(x_e0)
            idx = sample_steps(self.execution_steps, cost.sample_every_steps)
            steps = torch.tensor(idx, dtype=torch.int64)
            q_s, qd_s = every.q[idx], every.qd[idx]
        else:
            z = execute(self.exec_net, x_e0, self.execution_steps)
            if cost.has_residuals:
                s = rollout_sampled(self.arm, start, z, cost.sample_every_steps)
                steps, q_s, qd_s = s.steps, s.q, s.qd
        p_S = self.task.start_hand(dtype=targets.dtype, device=targets.device)
        if cost.has_residuals:
            S, B = q_s.shape[:2]
            pos, jac = self.arm.kinematics.position_and_jacobian(q_s.reshape(S * B, 2))
            vel = (jac @ qd_s.reshape(S * B, 2, 1)).squeeze(-1)
            pos, vel = pos.reshape(S, B, 2), vel.reshape(S, B, 2)
            time_s = steps.to(dtype=targets.dtype, device=targets.device) * self.arm.dt
            res = cost.residuals(time_s, pos, vel, p_S, targets)
            p, v = pos[-1], vel[-1]
        else:
            if every is not None:
                p, v = self._final_hand_of(every)
            else:
                p, v = self.arm.hand(simulate(self.arm, z, start, record=False))
            res = targets.new_zeros(targets.shape[0], 0)
        return TrajectoryTerms(p, v, res, cost.effort(z))

    def _fused_reach(self, x_e0: torch.Tensor) -> tuple[torch.Tensor, ArmState]:
        """Excitations (T, B, 9) and every arm state ((T + 1, B, width) fields) of reaches from
        x_e0, differentiable by the fused adjoint (``neuromotor.adjoint``)."""
        from .adjoint import fused_execute, fused_states

        z = fused_execute(self.exec_net, x_e0, self.execution_steps)
        return z, fused_states(self.arm, self.start_state(x_e0.shape[0]), z)

    def _final_hand_of(self, every: ArmState) -> tuple[torch.Tensor, torch.Tensor]:
        """Hand position and velocity at the last of stacked states."""
        return self.arm.hand(ArmState(every.q[-1], every.qd[-1], every.activation[-1]))

    def loss_from_initial_states(self, x_e0: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """The task's loss (batch,) m^2 of reaches from x_e0 (batch, N) to targets (batch, 2) m."""
        return self.outcome(x_e0, targets).loss

    def score(self, x_e0: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The task's loss (batch,) m^2 and final error (batch,) mm from one rollout."""
        o = self.outcome(x_e0, targets)
        return o.loss, o.error_mm

    def final_error_mm(self, x_e0: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Final distance to the targets (batch,), mm, of reaches from x_e0 (batch, N)."""
        self._check_batch(x_e0, targets)
        return self.task.final_error_mm(self.final_hand(x_e0)[0], targets)

    def loss_from_inputs(
        self,
        prep_net: nn.Module,
        targets: torch.Tensor,
        noise: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Prepare from the task input of ``targets`` (batch, 2) m, then reach.

        Args:
            prep_net: a ``PreparationRNN`` (or ``OneRNN``).
            targets: (batch, 2) target positions, m.
            noise: (steps, batch, N) node noise, or None.

        Returns:
            loss: (batch,) eq. (32), m^2; x_e0: (batch, N) the prepared initial states.
        """
        x_e0 = prepare(prep_net, self.task.input(targets), noise)
        return self.loss_from_initial_states(x_e0, targets), x_e0

    def reach(self, x_e0: torch.Tensor) -> Reach:
        """A recorded reach from x_e0 (batch, N): potentials, excitations and the trajectory."""
        x_e, z = self.exec_net.execute(x_e0, self.execution_steps)
        traj = simulate(self.arm, z, self.start_state(x_e0.shape[0]), record=True)
        return Reach(x_e=x_e, z=z, trajectory=traj)

    @staticmethod
    def _check_batch(x_e0: torch.Tensor, targets: torch.Tensor) -> None:
        if not torch.is_tensor(x_e0) or x_e0.ndim != 2:
            got = tuple(x_e0.shape) if torch.is_tensor(x_e0) else type(x_e0).__name__
            raise ValueError(f"x_e0 must have shape (batch, N), got {got}")
        if not torch.is_tensor(targets) or targets.shape != (x_e0.shape[0], 2):
            got = tuple(targets.shape) if torch.is_tensor(targets) else type(targets).__name__
            raise ValueError(f"targets must have shape ({x_e0.shape[0]}, 2) in m, got {got}")
