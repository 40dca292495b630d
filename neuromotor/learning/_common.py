"""What every learner of the preparation network checks and keeps (node perturbation, BPTT)."""

from __future__ import annotations

import torch
from torch import nn

PARAMS = ("J_p", "B_p", "b_p")
"""The learned parameters of a ``PreparationRNN`` or ``OneRNN``, in this order."""


def learner_inputs(
    config, config_type: type, prep_net: nn.Module, targets: torch.Tensor
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Check a learner's configuration and targets.

    Returns:
        the targets in the network's dtype and device, and its learned parameters (``PARAMS``).

    Raises:
        ValueError: a configuration of another type, or targets that are not (n_targets, 2).
    """
    if not isinstance(config, config_type):
        raise ValueError(f"config must be a {config_type.__name__}, got {type(config)}")
    if not torch.is_tensor(targets) or targets.ndim != 2 or targets.shape[1] != 2:
        raise ValueError("targets must be a (n_targets, 2) tensor, m")
    return targets.to(prep_net.J_p), [getattr(prep_net, name) for name in PARAMS]


class DivergenceGuard:
    """Back to the best weights when the error rises: the one guard of every learner.

    The learner reads an exact error of its current weights at each update (the noise-free
    rollouts of node perturbation's baseline, BPTT's own rollouts). When the mean exceeds
    ``ratio`` times the best mean seen so far, the weights go back to the best ones, the
    optimizer's moments are cleared, the update is skipped and the step multiplier ``scale``
    is multiplied by ``backoff``; each later update without a reset lets it recover by
    ``1 / backoff ** (1 / recovery_updates)``, up to 1.

    Args:
        ratio: the rise that counts as divergence, > 1, or None (no guard: ``check`` only
            returns False and ``scale`` stays 1).
        backoff: step factor per reset, in (0, 1).
        recovery_updates: updates without a reset that undo one back-off.
    """

    def __init__(self, ratio: float | None, backoff: float, recovery_updates: int) -> None:
        self.ratio = ratio
        self.backoff = backoff
        self.recovery_updates = recovery_updates
        self.scale = 1.0
        self.best: dict | None = None  # best weights so far and their errors (mm)
        self.resets = 0

    def check(self, error_mm: torch.Tensor, params, optimizer) -> bool:
        """Track the best weights; go back to them on a rise (returns True: skip the update)."""
        if self.ratio is None:
            return False
        err = float(error_mm.mean())
        best = None if self.best is None else float(self.best["error_mm"].mean())
        if best is None or err < best:
            self.best = {
                "error_mm": error_mm.detach().clone(),
                "params": [p.detach().clone() for p in params],
            }
        elif err > self.ratio * best:
            with torch.no_grad():
                for p, b in zip(params, self.best["params"], strict=True):
                    p.copy_(b)
            optimizer.state.clear()  # fresh moments and bias correction
            self.scale *= self.backoff
            self.resets += 1
            return True
        self.scale = min(1.0, self.scale / self.backoff ** (1.0 / self.recovery_updates))
        return False

    def state_dict(self) -> dict:
        """``backoff_scale``, ``resets`` and ``best`` (the keys of the learners' checkpoints)."""
        return {
            "backoff_scale": self.scale,
            "resets": self.resets,
            "best": None
            if self.best is None
            else {
                "error_mm": self.best["error_mm"].clone(),
                "params": [p.clone() for p in self.best["params"]],
            },
        }

    def load_state_dict(self, state: dict, params) -> None:
        """Restore ``state_dict()`` onto ``params``' dtype and device."""
        self.scale = float(state.get("backoff_scale", 1.0))
        self.resets = int(state.get("resets", 0))
        best = state.get("best")
        self.best = (
            None
            if best is None
            else {
                "error_mm": best["error_mm"].to(params[0].device).clone(),
                "params": [b.to(p).clone() for p, b in zip(params, best["params"], strict=True)],
            }
        )


class GuardedLearner:
    """The divergence guard's readings on a learner that holds one as ``self.guard``."""

    guard: DivergenceGuard

    @property
    def backoff_scale(self) -> float:
        """The divergence guard's step multiplier."""
        return self.guard.scale

    @property
    def resets(self) -> int:
        """How often the divergence guard went back to the best weights."""
        return self.guard.resets

    @property
    def best(self) -> dict | None:
        """The best weights so far and their errors (mm), or None."""
        return self.guard.best
