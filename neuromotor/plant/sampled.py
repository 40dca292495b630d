"""A record-free rollout that also keeps the arm's state at every k-th step.

Trajectory costs (``neuromotor.task.TrajectoryCost``) need the hand along the reach, while the
fast rollouts (``Arm.rollout(..., record=False)``, compiled or not) keep only the final state.
``rollout_sampled`` runs the same record-free rollout in segments of ``every`` steps and keeps the
joint angles and velocities at the segment ends, so it costs the record-free rollout plus one
small copy per sample, and it uses whatever fast path the arm has (a compiled step included).
The final state is ``Arm.rollout(state0, u, record=False)``'s, bit for bit: the steps are the
same operations in the same order (for a compiled arm, when ``every`` is a multiple of its
``chunk_steps``, so that no step moves between the compiled chunks and the eager remainder).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .arm import Arm, ArmState

__all__ = ["SampledRollout", "sample_steps", "rollout_sampled"]


@dataclass(frozen=True)
class SampledRollout:
    """The state at the sample steps of a rollout (time-major).

    Attributes:
        steps: (S,) int64 step indices of the samples, 0 (the start) to T (the end).
        q: (S, batch, 2) joint angles at those steps, rad.
        qd: (S, batch, 2) joint velocities, rad/s.
        final_state: the state after the last step.
    """

    steps: torch.Tensor
    q: torch.Tensor
    qd: torch.Tensor
    final_state: ArmState


def sample_steps(total_steps: int, every: int) -> list[int]:
    """``0, every, 2 every, ...`` up to ``total_steps``, which is always the last sample."""
    for name, v in (("total_steps", total_steps), ("every", every)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    steps = list(range(0, total_steps, every))
    return steps + [total_steps]


def rollout_sampled(arm: Arm, state0: ArmState, u: torch.Tensor, every: int) -> SampledRollout:
    """``arm.rollout(state0, u, record=False)`` that keeps the state every ``every`` steps.

    Args:
        arm: the plant (compiled or not).
        state0: initial state, batch B.
        u: (T, B, 9) excitations, time-major; ``u[t]`` acts over [t dt, (t + 1) dt).
        every: steps between samples (the last segment may be shorter).

    Returns:
        ``SampledRollout`` with the samples at ``sample_steps(T, every)``; differentiable.
    """
    if not torch.is_tensor(u) or u.ndim != 3:
        raise ValueError(f"u must have shape (T, batch, 9), got {getattr(u, 'shape', type(u))}")
    steps = sample_steps(u.shape[0], every)
    state = state0
    qs, qds = [state.q], [state.qd]
    for a, b in zip(steps[:-1], steps[1:], strict=True):
        state = arm.rollout(state, u[a:b], record=False)
        qs.append(state.q)
        qds.append(state.qd)
    return SampledRollout(
        steps=torch.tensor(steps, dtype=torch.int64),
        q=torch.stack(qs),
        qd=torch.stack(qds),
        final_state=state,
    )
