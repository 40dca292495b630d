"""The arm's step with the batch as the last dimension, for the compiled rollout.

The plant's modules work on ``(batch, features)`` tensors. Compiled by TorchInductor for the
CPU, their kernels vectorize along the last, 9- or 2-wide dimension, and at large batch most of
each vector lane is wasted. ``Arm.compile(layout="batch-last")`` therefore runs the arm's own
step (``Arm._step`` with ``batch_last=True``: the same code, not a copy) on ``(features, batch)``
tensors, so that the generated loops run along the batch:

- geometry: ``MuscleGeometry._lengths_and_gradient`` contracts the monomial coefficients with
  the tensor products of the powers laid out as (I, B) and (J, B) (``_basis.powers`` and
  ``_basis.contract``, the evaluator of both layouts);
- muscles: the library's elementwise muscle and tendon code, through :class:`LaneMuscles`, a view
  of the muscles whose constants have shape (M, 1);
- skeleton: ``Skeleton._acceleration``, whose fitted terms, floored Schur complement and written-out
  Christoffel terms work entry by entry, the same for both layouts;
- integration: the arm's integrator object, for both tendon models.

This module holds only that view, and :func:`step`, one step of an arm on batch-last tensors.
"""

from __future__ import annotations

import torch

from .muscle import CompliantTendon, MuscleConstants, RigidTendon, ThelenMuscles

__all__ = ["supports", "step", "LaneMuscles"]


def supports(arm) -> bool:
    """Whether ``arm`` can use the batch-last step: the library's tendon models and its own
    muscle, geometry and skeleton classes (any integrator)."""
    from .geometry import MuscleGeometry
    from .skeleton import Skeleton

    return (
        isinstance(arm.tendon, RigidTendon | CompliantTendon)
        and type(arm.muscles) is ThelenMuscles
        and type(arm.geometry) is MuscleGeometry
        and type(arm.skeleton) is Skeleton
    )


class LaneMuscles:
    """The arm's muscles seen with (M, 1) constants, for (M, batch) tensors."""

    def __init__(self, muscles: ThelenMuscles):
        self._m = muscles
        self.curves = muscles.curves

    def constants(self, like: torch.Tensor) -> MuscleConstants:
        return self._m.constants(like, batch_last=True)

    # ThelenMuscles' elementwise methods, run against the (M, 1) constants above
    clamp_activation = ThelenMuscles.clamp_activation
    activation_rate = ThelenMuscles.activation_rate
    fiber_geometry = ThelenMuscles.fiber_geometry
    rigid_fiber = ThelenMuscles.rigid_fiber
    rigid_fiber_length = ThelenMuscles.rigid_fiber_length
    active_force_length = ThelenMuscles.active_force_length
    passive_force_length = ThelenMuscles.passive_force_length
    tendon_force_length = ThelenMuscles.tendon_force_length
    force_velocity = ThelenMuscles.force_velocity


def step(arm, q, qd, a, u, fiber_length=None):
    """One step of ``arm`` (dt, over its sub-steps) on (2, B), (2, B), (M, B), (M, B) tensors.

    ``fiber_length`` (M, B) for a compliant tendon. Returns the new (q, qd, a), and the new fibre
    lengths as a fourth entry for a compliant tendon.
    """
    from .arm import ArmState

    s = arm._step(ArmState(q, qd, a, fiber_length), u, True)[0]
    if arm.tendon.has_state:
        return s.q, s.qd, s.activation, s.fiber_length
    return s.q, s.qd, s.activation
