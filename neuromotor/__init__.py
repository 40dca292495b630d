"""neuromotor: motor-cortex-inspired control of a differentiable musculoskeletal arm.

The public API, re-exported from the modules (see the docs' architecture page):

- the plant (`neuromotor.plant`): `Arm`, `ArmState`, tendon models, integrators, the fitted parts;
- the networks (`neuromotor.networks`): `PreparationRNN`, `ExecutionRNN`, `OneRNN` and their
  initialization configurations;
- the task and rollouts (`neuromotor.task`, `neuromotor.rollout`): `CenterOutTask`, `Reacher`;
- rapid generalization (`neuromotor.generalization`): `LatentSpace`, `CMAESSearch`, ...;
- the fault-tolerance analysis (`neuromotor.analysis`): the observability Gramian.
"""

from .networks import (
    EXECUTION_STEPS,
    PREPARATION_STEPS,
    ExecutionInit,
    ExecutionRNN,
    OneRNN,
    PreparationInit,
    PreparationRNN,
    spectral_radius,
)
from .plant import (
    MUSCLE_NAMES,
    RK4,
    Arm,
    ArmState,
    CompliantTendon,
    ExplicitEuler,
    HandKinematics,
    JointLimits,
    MuscleGeometry,
    MuscleTable,
    RigidTendon,
    SemiImplicitEuler,
    Skeleton,
    ThelenCurves,
    ThelenMuscles,
    Trajectory,
)
from .rollout import Reacher, execute, prepare
from .task import TARGET_NAMES, CenterOutTask

__version__ = "0.1.0"

__all__ = [
    "Arm",
    "ArmState",
    "CenterOutTask",
    "CompliantTendon",
    "EXECUTION_STEPS",
    "ExecutionInit",
    "ExecutionRNN",
    "ExplicitEuler",
    "HandKinematics",
    "JointLimits",
    "MUSCLE_NAMES",
    "MuscleGeometry",
    "MuscleTable",
    "OneRNN",
    "PREPARATION_STEPS",
    "PreparationInit",
    "PreparationRNN",
    "RK4",
    "Reacher",
    "RigidTendon",
    "SemiImplicitEuler",
    "Skeleton",
    "TARGET_NAMES",
    "ThelenCurves",
    "ThelenMuscles",
    "Trajectory",
    "execute",
    "prepare",
    "spectral_radius",
]
