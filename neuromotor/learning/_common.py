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
