"""Backpropagation through time: the gradient baseline for node perturbation.

The same preparation network, the same loss (eq. 32) and the same episode accounting (one
episode = one rollout of one target): each update rolls out ``repeats`` copies of every target
noise-free, back-propagates the mean loss through the arm, the execution network and the
preparation network (``torch.autograd``), and takes one ``torch.optim.Adam`` step on
``J_p, B_p, b_p``. For a ``OneRNN`` the gradient also flows through the execution stage, which
shares ``J_p`` and ``b_p`` (node perturbation sees only the preparation stage).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn

from ..rollout import Reacher
from ._common import learner_inputs

__all__ = ["BPTTConfig", "BPTT"]


@dataclass(frozen=True)
class BPTTConfig:
    """Hyperparameters of the BPTT baseline.

    Attributes:
        lr: Adam step size at the start.
        lr_final: step size at the end of the budget (geometric schedule), or None (constant).
        beta1, beta2, eps: Adam's parameters.
        repeats: copies of each target per update (episodes per update = repeats x n_targets;
            the rollouts are noise-free, so copies only cost time; 1 by default).
        max_grad_norm: clip the gradient of ``(J_p, B_p, b_p)`` to this norm, or None.
    """

    lr: float = 3e-3
    lr_final: float | None = None
    beta1: float = 0.9
    beta2: float = 0.999
    eps: float = 1e-8
    repeats: int = 1
    max_grad_norm: float | None = None

    def __post_init__(self) -> None:
        for name in ("lr", "eps") + (("lr_final",) if self.lr_final is not None else ()):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (0 < v < math.inf):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        for name in ("beta1", "beta2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (0.0 <= v < 1.0):
                raise ValueError(f"{name} must be in [0, 1), got {v!r}")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be a positive integer, got {self.repeats!r}")
        if self.max_grad_norm is not None and not (0 < self.max_grad_norm < math.inf):
            raise ValueError(f"max_grad_norm must be positive, got {self.max_grad_norm!r}")


class BPTT:
    """Adam on the exact gradient of the mean loss (eq. 32) through the plant.

    Args:
        config: the hyperparameters.
        prep_net: ``PreparationRNN`` or ``OneRNN``.
        reacher: the task, the execution network and the arm.
        targets: (n_targets, 2) training targets, m.
    """

    def __init__(
        self, config: BPTTConfig, prep_net: nn.Module, reacher: Reacher, targets: torch.Tensor
    ) -> None:
        self.targets, self.params = learner_inputs(config, BPTTConfig, prep_net, targets)
        self.config = config
        self.net = prep_net
        self.reacher = reacher
        c = config
        self.optimizer = torch.optim.Adam(self.params, lr=c.lr, betas=(c.beta1, c.beta2), eps=c.eps)

    @property
    def episodes_per_update(self) -> int:
        return self.config.repeats * self.targets.shape[0]

    def step(self, progress: float) -> dict:
        """One Adam step on the mean loss.

        Returns:
            dict with ``episodes``, ``loss`` (mean, m^2), ``noise_free_loss`` and
            ``noise_free_error_mm`` ((n_targets,) before the step) and ``step_norm``.
        """
        c = self.config
        n = self.targets.shape[0]
        targets = self.targets.repeat(c.repeats, 1)
        x_e0 = self.net.final_state(self.reacher.task.input(targets))
        outcome = self.reacher.outcome(x_e0, targets)
        loss = outcome.loss  # eq. (32)
        if not torch.isfinite(loss).all():
            raise FloatingPointError("non-finite loss in a BPTT rollout")
        self.optimizer.zero_grad(set_to_none=True)
        loss.mean().backward()
        if c.max_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.params, c.max_grad_norm)
        lr = c.lr if c.lr_final is None else c.lr * (c.lr_final / c.lr) ** min(max(progress, 0), 1)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        before = [p.detach().clone() for p in self.params]
        self.optimizer.step()
        with torch.no_grad():
            sq = [((w - b).double() ** 2).sum() for w, b in zip(self.params, before, strict=True)]
            step_norm = float(torch.sqrt(sum(sq)))
        per_target = loss.detach().view(c.repeats, n).mean(0)
        error_mm = outcome.error_mm.detach().view(c.repeats, n)
        return {
            "episodes": len(targets),
            "loss": float(loss.detach().mean()),
            "noise_free_loss": per_target,
            "noise_free_error_mm": error_mm.mean(0),
            "step_norm": step_norm,
        }

    def state_dict(self) -> dict:
        return {"optimizer": copy.deepcopy(self.optimizer.state_dict())}

    def load_state_dict(self, state: dict) -> None:
        try:
            self.optimizer.load_state_dict(state["optimizer"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"BPTT state does not fit this learner: {exc}") from exc
