"""Tasks of the envs: where the trials start and aim, when they go, what pushes, what they cost.

A task is a frozen dataclass with

- ``duration_s``: the episode length, s;
- ``n_inputs``: entries of its part of the observation;
- ``field``: a :class:`~neuromotor.envs.forces.ViscousField` or None;
- ``bind(arm)``: the task checked against the plant (start posture and every target inside the
  workspace, through :class:`~neuromotor.task.CenterOutTask`'s workspace check);
- ``sample(env, batch, generator, dtype, device, options) -> Trial``: a batch of trials (the
  env gives the control step ``env.dt``);
- ``schedule(trial, n_steps) -> Schedule``: the task inputs, goals and cost weights of every
  control step, built once per episode.

The cost of a step is ``w_p ||p - g_k||^2 + w_u mean(u^2)`` (m^2), plus eq. (32)'s
``gamma2 ||v||^2`` on the last step, with ``g_k`` the goal at step k: the start before the go
cue (and throughout a catch trial), the target after it.

The paper's open-loop center-out reach is :class:`PaperCenterOut`: the ``CenterOutTask`` of
``neuromotor.task`` (its start posture, targets A-H and loss eq. (32), not a copy), run for the
execution period, with the loss of eq. (32) at the final step only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from dataclasses import field as _field

import torch

from ..task import CenterOutTask
from .forces import ViscousField

__all__ = [
    "Trial",
    "Schedule",
    "step_cost",
    "ReachCost",
    "RandomTargetReach",
    "DelayedCenterOut",
    "CurlFieldReach",
    "PostureHold",
    "PaperCenterOut",
]

NEVER = 2**31 - 1
"""The step index of an event that does not happen (a catch trial's go cue)."""


@dataclass(frozen=True)
class Trial:
    """A batch of trials, (batch, ...) tensors.

    Attributes:
        start_q: (batch, 2) start joint angles, rad.
        start_hand: (batch, 2) start hand position, m.
        target: (batch, 2) target hand position, m.
        go_step: (batch,) control step of the go cue (``NEVER`` on catch trials).
        catch: (batch,) bool, no go cue: the hand must stay at the start.
        field_on: (batch,) bool, the task's force field acts.
        hand_load_N: (batch, 2) step-load force at the hand, N.
        joint_load_Nm: (batch, 2) step-load torque at the joints, N m.
        load_on_step, load_off_step: (batch,) the load acts for ``on <= k < off``.
    """

    start_q: torch.Tensor
    start_hand: torch.Tensor
    target: torch.Tensor
    go_step: torch.Tensor
    catch: torch.Tensor
    field_on: torch.Tensor
    hand_load_N: torch.Tensor
    joint_load_Nm: torch.Tensor
    load_on_step: torch.Tensor
    load_off_step: torch.Tensor

    @property
    def batch_size(self) -> int:
        return self.start_q.shape[0]

    def goal(self, k: int) -> torch.Tensor:
        """(batch, 2) goal of step k: the target from the go cue on, else the start, m."""
        go = (self.go_step <= k).unsqueeze(-1)
        return torch.where(go, self.target, self.start_hand)


@dataclass(frozen=True)
class Schedule:
    """An episode's inputs and cost terms for every control step k = 0..n, built at reset.

    The cost of step k (k >= 1, after the step's action) is
    ``weights[k, 0] ||p_k - goal[k]||^2 + weights[k, 1] ||v_k||^2 + weights[k, 2] mean(u_k^2)``.

    Attributes:
        inputs: (n + 1, batch, n_inputs) the task's part of the observation at each step.
        goal: (n + 1, batch, 2) goal hand position of each step, m.
        weights: (n + 1, 3) position (1), speed (s^2) and effort (m^2) weights of each step.
    """

    inputs: torch.Tensor
    goal: torch.Tensor
    weights: torch.Tensor


def step_cost(p, v, u, goal, weights) -> torch.Tensor:
    """(batch,) cost of one step from its :class:`Schedule` row (see there), m^2."""
    return (
        weights[0] * (p - goal).square().sum(-1)
        + weights[1] * v.square().sum(-1)  # eq. (32)'s speed term where set
        + weights[2] * u.square().mean(-1)
    )


@dataclass(frozen=True)
class ReachCost:
    """Weights of the per-step cost.

    Attributes:
        position: w_p, weight of the squared distance to the goal, per step (1).
        effort: w_u, weight of the mean squared excitation, m^2 (1e-4).
        final_speed_s2: gamma2 of eq. (32) on the last step's squared hand speed, s^2 (0.005).
    """

    position: float = 1.0
    effort: float = 1e-4
    final_speed_s2: float = 0.005

    def __post_init__(self) -> None:
        for name in ("position", "effort", "final_speed_s2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ReachCost.{name} must be finite and >= 0, got {v!r}")


def _options(options, allowed: tuple[str, ...]) -> dict:
    options = dict(options or {})
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown task options {unknown}; allowed are {sorted(allowed)}")
    return options


class _Task:
    """What the tasks share: the workspace (a bound CenterOutTask), trials, inputs, the cost."""

    center: CenterOutTask
    duration_s: float
    cost_weights: ReachCost
    field: ViscousField | None = None
    n_inputs = 3  # target relative to the start / radius (2), go cue (1)
    OPTIONS: tuple[str, ...] = ()

    def _check_common(self) -> None:
        if not isinstance(self.center, CenterOutTask):
            raise ValueError(f"center must be a CenterOutTask, got {type(self.center).__name__}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be positive and finite, got {self.duration_s!r}")
        if not isinstance(self.cost_weights, ReachCost):
            raise ValueError(f"cost_weights must be a ReachCost, got {self.cost_weights!r}")

    def bind(self, arm):
        """The task with its workspace bound to ``arm.kinematics`` (checks posture, targets)."""
        return replace(self, center=self.center.bind(arm.kinematics))

    def _start(self, batch: int, dtype, device):
        q = self.center.start_posture(dtype=dtype, device=device).expand(batch, 2)
        p = self.center.start_hand(dtype=dtype, device=device).expand(batch, 2)
        return q, p

    def _trial(self, q, p, target, go_step, catch=None, field_on=None, load=None) -> Trial:
        B, dev = q.shape[0], q.device
        z2 = torch.zeros(B, 2, dtype=q.dtype, device=dev)
        never = torch.full((B,), NEVER, dtype=torch.long, device=dev)
        catch = torch.zeros(B, dtype=torch.bool, device=dev) if catch is None else catch
        field_on = torch.zeros(B, dtype=torch.bool, device=dev) if field_on is None else field_on
        hand, joint, on, off = (z2, z2, never, never) if load is None else load
        return Trial(q, p, target, go_step, catch, field_on, hand, joint, on, off)

    def schedule(self, trial: Trial, n_steps: int) -> Schedule:
        """Inputs, goals and weights of steps 0..n_steps.

        Inputs: ``(target - start) / radius`` (shown from the start) and the go cue (1 from the
        go step on, 0 before it and throughout a catch trial). Goals: ``Trial.goal``. Weights:
        ``cost_weights.position`` and ``.effort`` on every step after the first action, eq.
        (32)'s ``final_speed_s2`` on the last.
        """
        k = torch.arange(n_steps + 1, device=trial.go_step.device).unsqueeze(-1)
        go = trial.go_step.unsqueeze(0) <= k  # (n + 1, batch)
        rel = (trial.target - trial.start_hand) / self.center.radius_m
        rel = rel.unsqueeze(0).expand(n_steps + 1, -1, -1)
        inputs = torch.cat([rel, go.to(rel.dtype).unsqueeze(-1)], -1)
        goal = torch.where(
            go.unsqueeze(-1), trial.target.unsqueeze(0), trial.start_hand.unsqueeze(0)
        )
        w = self.cost_weights
        weights = torch.zeros(n_steps + 1, 3, dtype=rel.dtype, device=rel.device)
        weights[1:, 0] = w.position
        weights[1:, 2] = w.effort
        weights[-1, 1] = w.final_speed_s2
        return Schedule(inputs, goal, weights)


def _target_index(opts: dict, n_targets: int, batch: int, generator) -> torch.Tensor:
    """(batch,) indices into the targets: ``opts["target_index"]`` (checked), else drawn
    uniformly with ``generator``, or, without a generator, 0, 1, ... in turn."""
    if "target_index" in opts:
        idx = torch.as_tensor(opts["target_index"], dtype=torch.long)
        if idx.shape != (batch,) or bool((idx < 0).any()) or bool((idx >= n_targets).any()):
            raise ValueError(
                f"target_index must be {batch} integers in [0, {n_targets}), got {idx.tolist()}"
            )
        return idx
    if generator is None:
        return torch.arange(batch) % n_targets
    return torch.randint(n_targets, (batch,), generator=generator)


def _uniform_disk(n, radius, generator, dtype, device):
    """n points uniform on a disk of ``radius`` (sqrt of a uniform radius), (n, 2)."""
    r = radius * torch.rand(n, generator=generator, dtype=torch.float64).sqrt()
    th = 2 * math.pi * torch.rand(n, generator=generator, dtype=torch.float64)
    return torch.stack([r * th.cos(), r * th.sin()], -1).to(dtype=dtype, device=device)


@dataclass(frozen=True)
class RandomTargetReach(_Task):
    """Reach from the start posture to a target drawn uniformly on a disk around the start hand
    (MotorNet's ``RandomTargetReach``, here in a workspace region checked reachable).

    Attributes:
        center: start posture and the disk's radius (``radius_m``, 0.14 m: the paper's circle,
            whose points are checked reachable when bound).
        duration_s: episode length, s (0.6).
        cost_weights: the per-step cost.
    """

    center: CenterOutTask = _field(default_factory=CenterOutTask)
    duration_s: float = 0.6
    cost_weights: ReachCost = _field(default_factory=ReachCost)

    def __post_init__(self) -> None:
        self._check_common()

    def sample(self, env, batch, generator, dtype, device, options=None) -> Trial:
        _options(options, ())
        q, p = self._start(batch, dtype, device)
        target = p + _uniform_disk(batch, self.center.radius_m, generator, dtype, device)
        go = torch.zeros(batch, dtype=torch.long, device=device)
        return self._trial(q, p, target, go)


@dataclass(frozen=True)
class DelayedCenterOut(_Task):
    """Center-out reaching with an instructed delay: the target shows at the start, the go cue
    comes after a random delay; on catch trials it never comes and the hand must stay.

    Attributes:
        center: start posture and targets (``CenterOutTask(radius_m=0.1)``: 8 targets on a
            10 cm circle).
        delay_range_s: the go cue's time, uniform in this range, s ((0.1, 0.3)).
        catch_probability: fraction of catch trials (0.2).
        duration_s: episode length, s (0.7).
        cost_weights: the per-step cost.
    """

    center: CenterOutTask = _field(default_factory=lambda: CenterOutTask(radius_m=0.1))
    delay_range_s: tuple[float, float] = (0.1, 0.3)
    catch_probability: float = 0.2
    duration_s: float = 0.7
    cost_weights: ReachCost = _field(default_factory=ReachCost)
    OPTIONS = ("catch", "target_index")

    def __post_init__(self) -> None:
        self._check_common()
        lo, hi = (float(x) for x in self.delay_range_s)
        if not (0 <= lo <= hi < self.duration_s):
            raise ValueError(
                f"delay_range_s must satisfy 0 <= low <= high < duration_s = {self.duration_s}, "
                f"got {self.delay_range_s!r}"
            )
        object.__setattr__(self, "delay_range_s", (lo, hi))
        if not (0 <= self.catch_probability <= 1):
            raise ValueError(f"catch_probability must be in [0, 1], got {self.catch_probability!r}")

    def sample(self, env, batch, generator, dtype, device, options=None) -> Trial:
        """Options: ``catch`` (bool: every trial a catch trial, or none), ``target_index``
        ((batch,) ints into the targets: which target each trial shows)."""
        opts = _options(options, self.OPTIONS)
        q, p = self._start(batch, dtype, device)
        targets = self.center.targets(dtype=dtype, device=device)
        idx = _target_index(opts, len(targets), batch, generator)
        target = targets[idx.to(device)]
        lo, hi = self.delay_range_s
        t_go = lo + (hi - lo) * torch.rand(batch, generator=generator, dtype=torch.float64)
        dt = env.dt
        go = torch.round(t_go / dt).long().to(device)
        if "catch" in opts:
            catch = torch.full((batch,), bool(opts["catch"]), dtype=torch.bool)
        else:
            catch = torch.rand(batch, generator=generator) < self.catch_probability
        catch = catch.to(device)
        go = torch.where(catch, torch.full_like(go, NEVER), go)
        return self._trial(q, p, target, go, catch=catch)


@dataclass(frozen=True)
class CurlFieldReach(_Task):
    """Center-out reaches in a velocity-dependent field (Shadmehr & Mussa-Ivaldi 1994).

    Whether the field acts is chosen per ``reset``: ``options={"field": True}`` (field trials)
    or ``False`` (null-field and catch trials: the after-effects). :func:`curl_schedule` gives
    the classic sequence.

    Attributes:
        center: start posture and the 8 targets (10 cm circle).
        field: the field (a clockwise curl of 15 N s/m).
        duration_s: episode length, s (0.6).
        cost_weights: the per-step cost.
    """

    center: CenterOutTask = _field(default_factory=lambda: CenterOutTask(radius_m=0.1))
    field: ViscousField = _field(default_factory=ViscousField.curl)
    duration_s: float = 0.6
    cost_weights: ReachCost = _field(default_factory=ReachCost)
    OPTIONS = ("field", "target_index")

    def __post_init__(self) -> None:
        self._check_common()
        if not isinstance(self.field, ViscousField):
            raise ValueError(f"field must be a ViscousField, got {self.field!r}")

    def sample(self, env, batch, generator, dtype, device, options=None) -> Trial:
        """Options: ``field`` (bool, default False), ``target_index`` ((batch,) ints)."""
        opts = _options(options, self.OPTIONS)
        q, p = self._start(batch, dtype, device)
        targets = self.center.targets(dtype=dtype, device=device)
        idx = _target_index(opts, len(targets), batch, generator)
        on = torch.full((batch,), bool(opts.get("field", False)), dtype=torch.bool, device=device)
        go = torch.zeros(batch, dtype=torch.long, device=device)
        return self._trial(q, p, targets[idx.to(device)], go, field_on=on)


def curl_schedule(n_null: int, n_field: int, n_catch: int) -> list[bool]:
    """Field on/off per block of trials: null-field, field, then catch (field off)."""
    for name, n in (("n_null", n_null), ("n_field", n_field), ("n_catch", n_catch)):
        if int(n) != n or n < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {n!r}")
    return [False] * n_null + [True] * n_field + [False] * n_catch


@dataclass(frozen=True)
class PostureHold(_Task):
    """Hold the start posture; a step load at the hand switches on and the hand must return.

    Attributes:
        center: the posture (S, 50 and 90 deg).
        load_N: magnitude of the hand load, N (5); its direction is uniform per trial, or given
            by ``options={"direction_rad": (batch,)}``.
        onset_s: when the load switches on, s (0.1); it stays on to the end.
        duration_s: episode length, s (0.7).
        joint_load_Nm: a step torque at (shoulder, elbow) with the same onset, N m ((0, 0)).
        cost_weights: the per-step cost (the goal is the start throughout).
    """

    center: CenterOutTask = _field(default_factory=CenterOutTask)
    load_N: float = 5.0
    onset_s: float = 0.1
    duration_s: float = 0.7
    joint_load_Nm: tuple[float, float] = (0.0, 0.0)
    cost_weights: ReachCost = _field(default_factory=ReachCost)
    OPTIONS = ("direction_rad",)

    def __post_init__(self) -> None:
        self._check_common()
        if not (math.isfinite(self.load_N) and self.load_N >= 0):
            raise ValueError(f"load_N must be finite and >= 0, got {self.load_N!r}")
        if not (0 <= self.onset_s < self.duration_s):
            raise ValueError(f"onset_s must be in [0, duration_s), got {self.onset_s!r}")
        tj = tuple(float(x) for x in self.joint_load_Nm)
        if len(tj) != 2 or not all(math.isfinite(x) for x in tj):
            raise ValueError(
                f"joint_load_Nm must be two finite torques, got {self.joint_load_Nm!r}"
            )
        object.__setattr__(self, "joint_load_Nm", tj)

    n_inputs = 3

    def sample(self, env, batch, generator, dtype, device, options=None) -> Trial:
        opts = _options(options, self.OPTIONS)
        q, p = self._start(batch, dtype, device)
        if "direction_rad" in opts:
            th = torch.as_tensor(opts["direction_rad"], dtype=torch.float64).reshape(-1)
            if th.shape != (batch,):
                raise ValueError(f"direction_rad must have shape ({batch},), got {tuple(th.shape)}")
        else:
            th = 2 * math.pi * torch.rand(batch, generator=generator, dtype=torch.float64)
        F = self.load_N * torch.stack([th.cos(), th.sin()], -1)
        dt = env.dt
        on = torch.full((batch,), round(self.onset_s / dt), dtype=torch.long, device=device)
        off = torch.full((batch,), 2**31 - 1, dtype=torch.long, device=device)
        joint = torch.tensor(self.joint_load_Nm, dtype=dtype, device=device).expand(batch, 2)
        go = torch.full((batch,), NEVER, dtype=torch.long, device=device)
        load = (F.to(dtype=dtype, device=device), joint, on, off)
        return self._trial(q, p, p, go, load=load)


@dataclass(frozen=True)
class PaperCenterOut(_Task):
    """The paper's open-loop center-out reach as an env task.

    The ``CenterOutTask`` of the open-loop pipeline (start posture S, targets A-H at 14 cm,
    eq. (32)) for the execution period (0.27 s); the cost is eq. (32),
    ``task.loss(p_T, v_T, target)``, on the last step only. Its input is the preparation input
    ``task.input(target)`` and a go cue that is 1 throughout.

    Attributes:
        center: the paper's task (``CenterOutTask()``).
        duration_s: 0.27 s, the 270 execution steps.
    """

    center: CenterOutTask = _field(default_factory=CenterOutTask)
    duration_s: float = 0.27
    cost_weights: ReachCost = _field(default_factory=ReachCost)
    OPTIONS = ("target_index",)

    def __post_init__(self) -> None:
        self._check_common()

    def sample(self, env, batch, generator, dtype, device, options=None) -> Trial:
        opts = _options(options, self.OPTIONS)
        q, p = self._start(batch, dtype, device)
        targets = self.center.targets(dtype=dtype, device=device)
        idx = _target_index(opts, len(targets), batch, None)  # A-H in turn by default
        go = torch.zeros(batch, dtype=torch.long, device=device)
        return self._trial(q, p, targets[idx.to(device)], go)

    def schedule(self, trial: Trial, n_steps: int) -> Schedule:
        """Eq. (32) on the last step only: ``gamma1 ||p - target||^2 + gamma2 ||v||^2`` with the
        ``CenterOutTask``'s weights (``task.loss``), no cost before; inputs ``task.input``."""
        sched = super().schedule(trial, n_steps)
        goal = trial.target.unsqueeze(0).expand_as(sched.goal)
        weights = torch.zeros_like(sched.weights)
        weights[-1, 0] = self.center.gamma1
        weights[-1, 1] = self.center.gamma2_s2
        return Schedule(sched.inputs, goal, weights)
