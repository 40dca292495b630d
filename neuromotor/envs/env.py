"""A batched, differentiable environment: the arm, a task, the senses and external forces.

``ArmEnv`` follows Gymnasium's calls without importing it: ``reset(seed=..., options={
"batch_size": B, ...}) -> (obs, info)`` and ``step(action) -> (obs, cost, terminated,
truncated, info)``, on (batch, ...) torch tensors of the env's dtype and device. One step is a
recipe:

    external forces at the step's start (field F = B v at the hand, step loads) -> n plant steps
    of ``arm.dt`` under the held action and torques (``dynamics.ForcedStepper``: eager, or one
    compiled chunk) -> senses (hand, proprioception) -> delay lines and noise -> observation;
    the task's cost of the step.

Nothing is detached: the cost is a differentiable function of the actions, so a controller can
be trained by backpropagation through time through the env (BPTT).
"""

from __future__ import annotations

import contextlib
import math

import torch

from ..plant import Arm, ArmState
from .dynamics import ForcedStepper, joint_torque_of_hand_force
from .forces import StepLoad
from .observation import DelayLine, ObservationModel, delay_steps
from .tasks import RandomTargetReach, Trial

__all__ = ["ArmEnv"]

RESET_OPTIONS = ("batch_size", "deterministic")


class ArmEnv:
    """The batched env.

    Args:
        task: a task of ``neuromotor.envs.tasks`` (``RandomTargetReach()`` by default); checked
            against the arm's workspace here.
        arm: the plant (``Arm()``: rigid tendons, 1 ms steps).
        observation: delays and noise (``ObservationModel()``: 20 ms and 70 ms).
        dt: control step, s (10 ms); a whole number of the arm's steps ``arm.dt``.
        load: a ``StepLoad`` (hand force and joint torque from ``onset_s`` for ``duration_s``)
            added to the task's own loads on every trial, or None.
        compile: run the plant steps of a control step as one compiled chunk (the plant's fast
            path; the first step of each batch size compiles).
        layout: the stepper's layout (None: batch-last from 16 samples on).
        dtype: of every tensor (float32 by default).
        device: where every tensor lives (the CPU by default).

    Attributes:
        n_steps: control steps per episode (``task.duration_s / dt``).
        observation_size, action_size: entries of an observation and of an action (9).
        k: the current control step.
        state: the arm's ``ArmState``; trial: the episode's ``Trial``.
    """

    def __init__(
        self,
        task=None,
        arm: Arm | None = None,
        observation: ObservationModel | None = None,
        dt: float = 0.01,
        load: StepLoad | None = None,
        compile: bool = False,
        layout: str | None = None,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ) -> None:
        self.device = torch.device(device)
        self.dtype = dtype
        arm = Arm() if arm is None else arm
        if not isinstance(arm, Arm):
            raise ValueError(f"arm must be a neuromotor.plant.Arm, got {type(arm).__name__}")
        self.arm = arm.to(device=self.device)
        self.observation = ObservationModel() if observation is None else observation
        if not isinstance(self.observation, ObservationModel):
            raise ValueError(f"observation must be an ObservationModel, got {observation!r}")
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        n_sub = dt / self.arm.dt
        if abs(n_sub - round(n_sub)) > 1e-9 or round(n_sub) < 1:
            raise ValueError(
                f"dt = {dt!r} s must be a whole multiple of the arm's step {self.arm.dt!r} s"
            )
        self.dt = float(dt)
        if load is not None and not isinstance(load, StepLoad):
            raise ValueError(f"load must be a StepLoad or None, got {load!r}")
        self.load = load
        self.d_p = delay_steps(
            self.observation.proprioception_delay_s, dt, "proprioception_delay_s"
        )
        self.d_v = delay_steps(self.observation.vision_delay_s, dt, "vision_delay_s")
        self.task = (RandomTargetReach() if task is None else task).bind(self.arm)
        self.n_steps = max(1, round(self.task.duration_s / dt))
        self.stepper = ForcedStepper(
            self.arm,
            round(n_sub),
            self.observation.proprioception.sense,
            compile=compile,
            layout=layout,
        )
        self.action_size = self.arm.n_muscles
        self.observation_size = self.task.n_inputs + self.observation.size
        self.state: ArmState | None = None
        self.trial: Trial | None = None
        self.k = 0
        self._gen = torch.Generator()
        self._noise_gen = torch.Generator(device=self.device)
        self._gen.manual_seed(0)
        self._noise_gen.manual_seed(1)

    @contextlib.contextmanager
    def eager(self):
        """Context in which the control step runs eagerly even if compiled: for one-off episodes
        of a new batch size (each would compile)."""
        saved, self.stepper.use_compiled = self.stepper.use_compiled, False
        try:
            yield self
        finally:
            self.stepper.use_compiled = saved

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a batch of episodes.

        Args:
            seed: seeds the env's generators (trials and noise); None continues them.
            options: ``batch_size`` (1), ``deterministic`` (no sensory noise, False), and the
                task's own options (e.g. ``{"field": True}``, ``{"catch": True}``).

        Returns:
            (obs (batch, observation_size), info dict with ``trial`` and ``hand``).
        """
        opts = dict(options or {})
        B = opts.pop("batch_size", 1)
        if isinstance(B, bool) or int(B) != B or B < 1:
            raise ValueError(f"options['batch_size'] must be a positive integer, got {B!r}")
        B = int(B)
        self._deterministic = bool(opts.pop("deterministic", False))
        allowed = RESET_OPTIONS + tuple(self.task.OPTIONS)
        unknown = sorted(set(opts) - set(allowed))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; allowed are {sorted(allowed)}")
        if seed is not None:
            self._gen.manual_seed(int(seed))
            self._noise_gen.manual_seed(int(seed) + 1)
        self.trial = self.task.sample(self, B, self._gen, self.dtype, self.device, opts)
        q0 = self.trial.start_q.contiguous()
        a0 = self.task.center.baseline_activation
        with torch.no_grad():
            self.state = self.arm.rest_state(q0, a0)
        self.k = 0
        self._prepare_loads()
        self._schedule = self.task.schedule(self.trial, self.n_steps)
        self._geometry = self.stepper.geometry(self.state.q)
        p, J = self.arm.kinematics.position_and_jacobian(self.state.q)
        self._hand = (p, (J @ self.state.qd.unsqueeze(-1)).squeeze(-1), J)
        prop = self.observation.proprioception.sense(self.arm, self.state.q, self.state.qd)
        self._vision = DelayLine(self.d_v)
        self._prop = DelayLine(self.d_p)
        self._noise = None
        obs = self._observe(self._vision.fill(p), self._prop.fill(prop))
        return obs, {"trial": self.trial, "hand": p}

    def _prepare_loads(self) -> None:
        """The episode's field gain (batch, 1), field matrix (2, 2) and, per control step, the
        loads acting (n_steps, batch, 2): computed once, read as views in ``step``."""
        tr, f = self.trial, self.dtype
        like = tr.start_q
        field = self.task.field
        self._B = (
            torch.zeros(2, 2, dtype=f, device=self.device)
            if field is None
            else (field.matrix(like))
        )
        self._gain = tr.field_on.to(f).unsqueeze(-1)
        k = torch.arange(self.n_steps, device=self.device).unsqueeze(-1)
        on = ((tr.load_on_step <= k) & (k < tr.load_off_step)).to(f).unsqueeze(-1)
        self._hand_load = on * tr.hand_load_N  # (n_steps, batch, 2)
        self._joint_load = on * tr.joint_load_Nm
        if self.load is not None:  # the env's own step load, on every trial
            L = self.load
            t = k.to(torch.float64) * self.dt
            extra = ((t >= L.onset_s - 1e-9) & (t < L.onset_s + L.duration_s - 1e-9)).to(f)
            extra = extra.unsqueeze(-1)  # (n_steps, 1, 1)
            self._hand_load = self._hand_load + extra * torch.tensor(
                L.hand_force_N, dtype=f, device=self.device
            )
            self._joint_load = self._joint_load + extra * torch.tensor(
                L.joint_torque_Nm, dtype=f, device=self.device
            )

    NOISE_BLOCK = 64
    """Control steps of sensory noise drawn at once (one ``randn`` per block, not per step)."""

    def _observe(self, vision: torch.Tensor, prop: torch.Tensor) -> torch.Tensor:
        """``[inputs_k, vision, proprioception] + noise`` (the noise is zero on the inputs)."""
        obs = torch.cat([self._schedule.inputs[self.k], vision, prop], -1)
        m = self.observation
        if self._deterministic or (m.vision_noise_m == 0 and m.proprioception_noise == 0):
            return obs
        j = self.k % self.NOISE_BLOCK
        if self._noise is None or j == 0:
            n_in = self.task.n_inputs
            std = torch.tensor(
                [0.0] * n_in + [m.vision_noise_m] * 2 + [m.proprioception_noise] * prop.shape[-1],
                dtype=obs.dtype,
                device=obs.device,
            )
            draw = torch.randn(
                (self.NOISE_BLOCK, *obs.shape),
                generator=self._noise_gen,
                dtype=obs.dtype,
                device=obs.device,
            )
            self._noise = draw * std
        return obs + self._noise[j]

    def _check_action(self, action) -> torch.Tensor:
        B = self.trial.batch_size
        if not torch.is_tensor(action) or action.shape != (B, self.action_size):
            got = tuple(action.shape) if hasattr(action, "shape") else type(action).__name__
            raise ValueError(
                f"action must be a tensor of shape ({B}, {self.action_size}), got {got}"
            )
        lo, hi = torch.aminmax(action.detach())
        if not (float(lo) >= 0.0 and float(hi) <= 1.0):  # NaN fails both
            raise ValueError(
                f"action must be muscle excitations in [0, 1], got values in [{float(lo):.4g}, "
                f"{float(hi):.4g}]"
            )
        return action.to(self.dtype)

    def external_torque(self) -> torch.Tensor:
        """(batch, 2) external joint torques at the current step: the field and the hand load
        through ``J^T``, plus the joint load, N m (what ``step`` applies over the step)."""
        p, v, J = self._hand
        k = self.k
        F = self._gain * (v @ self._B.T) + self._hand_load[k]
        return joint_torque_of_hand_force(J, F) + self._joint_load[k]

    def step(self, action: torch.Tensor):
        """Advance every episode by ``dt`` under ``action`` (batch, 9) excitations in [0, 1].

        Returns:
            obs (batch, observation_size); cost (batch,) of the step (differentiable, m^2);
            terminated (False: episodes end by time); truncated (True at the last step); info
            with ``hand`` (batch, 2) and ``hand_velocity`` (batch, 2), m and m/s, undelayed.
        """
        if self.state is None:
            raise ValueError("call reset() before step()")
        if self.k >= self.n_steps:
            raise ValueError(f"the episode is over ({self.n_steps} steps): call reset()")
        u = self._check_action(action)
        p, v, J = self._hand
        k, sched = self.k, self._schedule
        self.state, p, v, J, prop, cost, self._geometry = self.stepper(
            self.state,
            u,
            v,
            J,
            self._B,
            self._gain,
            self._hand_load[k],
            self._joint_load[k],
            sched.goal[k + 1],
            sched.weights[k + 1],
            self._geometry,
        )
        self.k += 1
        self._hand = (p, v, J)
        obs = self._observe(self._vision.push(p), self._prop.push(prop))
        last = self.k == self.n_steps
        return obs, cost, False, last, {"hand": p, "hand_velocity": v}
