"""The differentiable musculoskeletal plant: Thelen muscles on a Lagrangian 2-DOF arm."""

from .arm import Arm, ArmState, Observation, Trajectory
from .geometry import MuscleGeometry
from .integrators import RK4, ExplicitEuler, Integrator, SemiImplicitEuler
from .kinematics import HandKinematics
from .muscle import (
    MUSCLE_NAMES,
    CompliantTendon,
    MuscleForces,
    MuscleTable,
    RigidTendon,
    ThelenCurves,
    ThelenMuscles,
)
from .skeleton import JointLimits, Skeleton

__all__ = [
    "Arm",
    "ArmState",
    "CompliantTendon",
    "ExplicitEuler",
    "HandKinematics",
    "Integrator",
    "JointLimits",
    "MUSCLE_NAMES",
    "MuscleForces",
    "MuscleGeometry",
    "MuscleTable",
    "Observation",
    "RK4",
    "RigidTendon",
    "SemiImplicitEuler",
    "Skeleton",
    "ThelenCurves",
    "ThelenMuscles",
    "Trajectory",
]
