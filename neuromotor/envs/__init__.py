"""Environments for feedback control of the arm (batched torch; Gymnasium in ``envs.gym``).

``ArmEnv`` composes the plant (``neuromotor.plant.Arm``), a task (``tasks``), an observation
model (``observation``: delayed, noisy proprioception and vision) and external forces
(``forces``: a velocity-dependent field, step loads). This package does not import Gymnasium;
``neuromotor.envs.gym`` does (the ``gym`` extra).
"""

from .controllers import (
    GRUPolicy,
    PolicyTrainingConfig,
    load_policy,
    rollout_policy,
    save_policy,
    train_policy,
)
from .dynamics import ForcedStepper, forced_step, joint_torque_of_hand_force
from .env import ArmEnv
from .forces import StepLoad, ViscousField
from .observation import (
    DelayLine,
    JointProprioception,
    MuscleProprioception,
    ObservationModel,
)
from .tasks import (
    CurlFieldReach,
    DelayedCenterOut,
    PaperCenterOut,
    PostureHold,
    RandomTargetReach,
    ReachCost,
    Schedule,
    Trial,
    curl_schedule,
)

__all__ = [
    "ArmEnv",
    "CurlFieldReach",
    "DelayLine",
    "DelayedCenterOut",
    "ForcedStepper",
    "GRUPolicy",
    "PolicyTrainingConfig",
    "JointProprioception",
    "MuscleProprioception",
    "ObservationModel",
    "PaperCenterOut",
    "PostureHold",
    "RandomTargetReach",
    "ReachCost",
    "Schedule",
    "StepLoad",
    "Trial",
    "ViscousField",
    "curl_schedule",
    "forced_step",
    "joint_torque_of_hand_force",
    "load_policy",
    "rollout_policy",
    "save_policy",
    "train_policy",
]
