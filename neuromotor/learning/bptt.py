"""Backpropagation through time: the gradient baseline for node perturbation.

The same preparation network, the same loss (eq. 32) and the same episode accounting (one
episode = one rollout of one target): each update rolls out ``repeats`` copies of every target
noise-free, back-propagates the mean loss through the arm, the execution network and the
preparation network (``torch.autograd``), and takes one ``torch.optim.Adam`` step on
``J_p, B_p, b_p``. For a ``OneRNN`` the gradient also flows through the execution stage, which
shares ``J_p`` and ``b_p`` (node perturbation sees only the preparation stage).

The gradient runs through 371 steps of recurrent networks (101 preparation steps of a network
whose Table I recurrence has a spectral radius above 1, then 270 execution steps) and the plant,
so its norm varies over orders of magnitude from one update to the next, and the loss falls by
four orders of magnitude over training. The options are the tools a practitioner uses there,
each off in the plain configuration (``BPTTConfig.untuned()``):

- ``max_grad_norm``: clip the gradient of ``(J_p, B_p, b_p)`` to a maximum norm before Adam sees
  it, so that a rare spike cannot inflate Adam's second moment (which would freeze the step for
  about ``1 / (1 - beta2)`` updates) or throw the weights far away;
- ``lr_final`` and ``schedule``: a step that decays over the budget (geometric or cosine), after
  an optional linear warm-up over ``warmup_updates`` updates;
- ``error_reference_mm``: the step multiplied by ``clip(err / error_reference_mm, min_factor, 1)``
  with ``err`` the mean final error of the update's rollouts, the same error-scaled step as node
  perturbation's default (``AdamStep``): Adam moves every weight by about the step size whatever
  the gradient's scale, so without it the step does not shrink as the loss falls;
- ``J_p_lr_factor``: a smaller step for the recurrent weights (one of them acts on all N rates);
- ``divergence_ratio``: node perturbation's divergence guard. The rollouts of an update are the
  noise-free reaches of the current weights, so their mean error is an exact reading: when it
  exceeds ``divergence_ratio`` times the best seen so far, the weights go back to the best ones,
  Adam's moments are reset, the update is skipped and the step size is multiplied by
  ``backoff`` (recovering by ``1 / backoff ** (1 / recovery_updates)`` per later update);
- ``reset_keeps_scale``: a reset of the guard keeps Adam's second moment and zeroes the first,
  so that the first step after a reset is not a full sign step (which tends to set off another
  reset); off, as node perturbation's guard, unless set.

``BPTTConfig.default()`` is the tuned combination (docs/learning.md has the table of what was
tried).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn

from ..adjoint import fused_prepare
from ..rollout import Outcome, Reacher
from ._common import DivergenceGuard, GuardedLearner, learner_inputs

__all__ = ["BPTTConfig", "BPTT", "SCHEDULES", "GRADIENTS"]

SCHEDULES = ("geometric", "cosine")
"""How the step goes from ``lr`` to ``lr_final`` over the budget."""

GRADIENTS = ("fused", "autograd")
"""How the gradient is computed: the fused adjoint of ``neuromotor.adjoint``, or eager autograd
through every operation (the reference; the same gradient to float32 rounding)."""


def _positive(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0 < v < math.inf):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class BPTTConfig:
    """Hyperparameters of the BPTT baseline.

    The bare constructor gives the plain configuration (``untuned()``) with whatever fields are
    named; ``default()`` is the tuned one that ``neuromotor train --method bptt`` uses.

    Attributes:
        lr: Adam step size at the start (after the warm-up), weights being dimensionless.
        lr_final: step size at the end of the budget, or None (constant).
        schedule: how the step goes from ``lr`` to ``lr_final`` with the fraction ``p`` of the
            budget spent: ``"geometric"`` (``lr (lr_final / lr) ** p``) or ``"cosine"``
            (``lr_final + (lr - lr_final) (1 + cos(pi p)) / 2``).
        warmup_updates: the step rises linearly from ``lr / warmup_updates`` to ``lr`` over
            this many updates (0: no warm-up).
        beta1, beta2, eps: Adam's moment decay rates and denominator floor.
        repeats: copies of each target per update (episodes per update = repeats x n_targets;
            the rollouts are noise-free, so copies only cost time; 1 by default).
        max_grad_norm: clip the gradient of ``(J_p, B_p, b_p)`` to this norm (of the gradient
            of the mean loss, m^2 per unit weight) before Adam's step, or None.
        J_p_lr_factor: step size of ``J_p`` relative to that of ``B_p`` and ``b_p``.
        error_reference_mm: error-scaled step: the step size is multiplied by
            ``clip(err / error_reference_mm, min_factor, 1)``, ``err`` the mean final error of
            the update's rollouts, mm (None: no scaling).
        min_factor: lower bound of the error-scaled factor, in (0, 1].
        divergence_ratio: divergence guard (see the module docstring), > 1, or None.
        backoff: step-size factor per reset of the guard, in (0, 1).
        recovery_updates: updates without a reset that undo one back-off.
        random_targets: targets drawn anew each update, uniformly on the disk of the task's
            ``radius_m`` around the start hand, rolled out beside the training targets (more
            reaches per update; 0: the training targets alone). The reported errors and the
            divergence guard read the training targets only.
        reset_keeps_scale: on a reset of the divergence guard, keep Adam's second moment and
            step count and zero its first moment only (False: clear both, as node
            perturbation does). A cleared Adam's first step is a sign step of the full step size,
            which often throws the weights out again at once (chains of resets, each halving
            the step); with the second moment kept the first step after a reset is a tenth of it.
        gradient: ``"fused"`` (the fused adjoint, ``neuromotor.adjoint``: the networks'
            closed-form adjoints and the plant's batched step Jacobians) or ``"autograd"``
            (eager autograd through every operation); the same gradient to float32 rounding.
    """

    lr: float = 3e-3
    lr_final: float | None = None
    schedule: str = "geometric"
    warmup_updates: int = 0
    beta1: float = 0.9
    beta2: float = 0.999
    eps: float = 1e-8
    repeats: int = 1
    max_grad_norm: float | None = None
    J_p_lr_factor: float = 1.0
    error_reference_mm: float | None = None
    min_factor: float = 0.01
    divergence_ratio: float | None = None
    backoff: float = 0.5
    recovery_updates: int = 50
    random_targets: int = 0
    gradient: str = "fused"
    reset_keeps_scale: bool = False

    def __post_init__(self) -> None:
        if self.gradient not in GRADIENTS:
            raise ValueError(f"gradient must be one of {GRADIENTS}, got {self.gradient!r}")
        _positive("lr", self.lr)
        _positive("eps", self.eps)
        _positive("J_p_lr_factor", self.J_p_lr_factor)
        for name in ("lr_final", "max_grad_norm", "error_reference_mm"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        for name in ("beta1", "beta2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (0.0 <= v < 1.0):
                raise ValueError(f"{name} must be in [0, 1), got {v!r}")
        for name, low in (
            ("repeats", 1),
            ("warmup_updates", 0),
            ("recovery_updates", 1),
            ("random_targets", 0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        if isinstance(self.min_factor, bool) or not (0 < self.min_factor <= 1):
            raise ValueError(f"min_factor must be in (0, 1], got {self.min_factor!r}")
        if self.divergence_ratio is not None and not (
            _positive("divergence_ratio", self.divergence_ratio) > 1
        ):
            raise ValueError(f"divergence_ratio must be > 1 or None, got {self.divergence_ratio!r}")
        if isinstance(self.backoff, bool) or not (0 < self.backoff < 1):
            raise ValueError(f"backoff must be in (0, 1), got {self.backoff!r}")
        if not isinstance(self.reset_keeps_scale, bool):
            raise ValueError(f"reset_keeps_scale must be a bool, got {self.reset_keeps_scale!r}")

    @classmethod
    def untuned(cls) -> BPTTConfig:
        """The untuned baseline: Adam at a constant 3e-3, no clipping, no schedule, no guard."""
        return cls(lr=3e-3)

    @classmethod
    def default(cls) -> BPTTConfig:
        """The tuned baseline (the default of ``neuromotor train --method bptt``).

        Node perturbation's default step (``AdamStep`` of ``NodePerturbationConfig.default()``)
        on the exact gradient: Adam at 1e-2 for ``B_p, b_p`` and 1e-3 for ``J_p``, the step
        scaled down with the mean error below 3 mm, back to the best weights at half the step
        when the error exceeds 2.5 times the best; no clipping, no schedule.
        docs/learning.md gives the measurements behind each choice.
        """
        return cls(
            lr=1e-2,
            J_p_lr_factor=0.1,
            error_reference_mm=3.0,
            min_factor=0.01,
            divergence_ratio=2.5,
            backoff=0.5,
            recovery_updates=50,
        )

    def lr_at(self, progress: float, update: int = 0) -> float:
        """Step size (before the error scaling and the guard's back-off) at ``progress`` in
        [0, 1] of the budget, for the learner's ``update``-th update (0-based; the warm-up)."""
        p = min(max(float(progress), 0.0), 1.0)
        lr = self.lr
        if self.lr_final is not None:
            if self.schedule == "geometric":
                lr = self.lr * (self.lr_final / self.lr) ** p
            else:
                lr = self.lr_final + (self.lr - self.lr_final) * 0.5 * (1.0 + math.cos(math.pi * p))
        if self.warmup_updates:
            lr *= min(1.0, (update + 1) / self.warmup_updates)
        return lr


class BPTT(GuardedLearner):
    """Adam on the exact gradient of the mean loss (eq. 32) through the plant.

    Args:
        config: the hyperparameters.
        prep_net: ``PreparationRNN`` or ``OneRNN``.
        reacher: the task, the execution network and the arm.
        targets: (n_targets, 2) training targets, m.
        generator: draws ``config.random_targets`` (CPU; its state is part of ``state_dict``);
            None: a generator seeded with 0.
    """

    def __init__(
        self,
        config: BPTTConfig,
        prep_net: nn.Module,
        reacher: Reacher,
        targets: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> None:
        self.targets, self.params = learner_inputs(config, BPTTConfig, prep_net, targets)
        self.config = config
        self.net = prep_net
        self.reacher = reacher
        c = config
        groups = [
            {"params": [prep_net.J_p], "lr_factor": c.J_p_lr_factor},
            {"params": [prep_net.B_p, prep_net.b_p], "lr_factor": 1.0},
        ]
        self.optimizer = torch.optim.Adam(groups, lr=c.lr, betas=(c.beta1, c.beta2), eps=c.eps)
        self.updates = 0  # Adam steps taken (the warm-up counts them)
        self.guard = DivergenceGuard(c.divergence_ratio, c.backoff, c.recovery_updates)
        self.generator = torch.Generator().manual_seed(0) if generator is None else generator

    @property
    def episodes_per_update(self) -> int:
        return self.config.repeats * self.targets.shape[0] + self.config.random_targets

    def _random_targets(self) -> torch.Tensor:
        """``random_targets`` points uniform on the task's disk around the start hand, m."""
        k = self.config.random_targets
        task = self.reacher.task
        ref = self.targets
        r = task.radius_m * torch.sqrt(torch.rand(k, generator=self.generator, dtype=torch.float64))
        phi = 2 * math.pi * torch.rand(k, generator=self.generator, dtype=torch.float64)
        p_S = task.start_hand(dtype=torch.float64)
        pts = p_S + r[:, None] * torch.stack([torch.cos(phi), torch.sin(phi)], -1)
        return pts.to(dtype=ref.dtype, device=ref.device)

    def rollout(self, random_targets: bool = True) -> tuple[torch.Tensor, Outcome]:
        """The update's reaches, differentiable by the configured gradient path.

        Args:
            random_targets: draw the configured random targets after the training targets
                (False: the training targets' ``repeats`` copies alone, no draw).

        Returns:
            the targets (batch, 2), m, and the task's ``Outcome`` of their reaches.
        """
        c = self.config
        targets = self.targets.repeat(c.repeats, 1)
        if random_targets and c.random_targets:
            targets = torch.cat([targets, self._random_targets()])
        u = self.reacher.task.input(targets)
        fused = c.gradient == "fused"
        x_e0 = fused_prepare(self.net, u) if fused else self.net.final_state(u)
        return targets, self.reacher.outcome(x_e0, targets, fused=fused)

    def step(self, progress: float) -> dict:
        """One Adam step on the mean loss.

        Args:
            progress: fraction of the budget spent, in [0, 1] (the schedule).

        Returns:
            dict with ``episodes``, ``loss`` (mean, m^2), ``noise_free_loss`` and
            ``noise_free_error_mm`` ((n_targets,) before the step), ``grad_norm`` (of the mean
            loss, before clipping; 0 when the guard reset the weights), ``lr`` (the step size
            used), ``step_norm`` and ``reset`` (True when the guard went back to the best
            weights; the update is then skipped).
        """
        c = self.config
        n = self.targets.shape[0]
        m = c.repeats * n  # the training targets come first
        targets, outcome = self.rollout()
        loss = outcome.loss  # eq. (32)
        if not torch.isfinite(loss).all():
            raise FloatingPointError("non-finite loss in a BPTT rollout")
        per_target = loss.detach()[:m].view(c.repeats, n).mean(0)
        error_mm = outcome.error_mm.detach()[:m].view(c.repeats, n).mean(0)
        info = {
            "episodes": len(targets),
            "loss": float(loss.detach().mean()),
            "noise_free_loss": per_target,
            "noise_free_error_mm": error_mm,
        }
        kept = (
            {p: dict(self.optimizer.state[p]) for p in self.params if p in self.optimizer.state}
            if c.reset_keeps_scale
            else {}
        )
        if self.guard.check(error_mm, self.params, self.optimizer):
            for p, st in kept.items():  # the guard cleared the moments: restore the second
                self.optimizer.state[p] = {**st, "exp_avg": torch.zeros_like(st["exp_avg"])}
            return {**info, "grad_norm": 0.0, "lr": 0.0, "step_norm": 0.0, "reset": True}
        self.optimizer.zero_grad(set_to_none=True)
        loss.mean().backward()
        grads = [p.grad for p in self.params]
        grad_norm = float(torch.sqrt(sum((g.double() ** 2).sum() for g in grads)))
        if not math.isfinite(grad_norm):
            raise FloatingPointError("non-finite gradient in a BPTT update")
        if c.max_grad_norm is not None and grad_norm > c.max_grad_norm:
            for g in grads:
                g.mul_(c.max_grad_norm / grad_norm)
        lr = c.lr_at(progress, self.updates) * self.backoff_scale
        if c.error_reference_mm is not None:  # error-scaled step
            ratio = float(error_mm.mean()) / c.error_reference_mm
            lr *= min(max(ratio, c.min_factor), 1.0)
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group["lr_factor"]
        before = [p.detach().clone() for p in self.params]
        self.optimizer.step()
        self.updates += 1
        with torch.no_grad():
            sq = [((w - b).double() ** 2).sum() for w, b in zip(self.params, before, strict=True)]
            step_norm = float(torch.sqrt(sum(sq)))
        return {**info, "grad_norm": grad_norm, "lr": lr, "step_norm": step_norm, "reset": False}

    def state_dict(self) -> dict:
        """Optimizer, update counter and guard state (not the weights)."""
        return {
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "updates": self.updates,
            **self.guard.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore ``state_dict()``; raises ValueError if it does not fit this learner."""
        try:
            self.optimizer.load_state_dict(state["optimizer"])
            self.updates = int(state.get("updates", 0))
            self.guard.load_state_dict(state, self.params)
            if "generator" in state:
                self.generator.set_state(state["generator"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise ValueError(f"BPTT state does not fit this learner: {exc}") from exc
