"""telesdm.kinematics: the PA10-6C model, gradient-descent IK, stylus mapping, force feedback.

A plain library (no Zenoh, no msgpack); see ``docs/kinematics.md``::

    from telesdm.kinematics import RobotModel, GradientDescentIK
    model = RobotModel.pa10()
    ik = GradientDescentIK(model, seed=0)
    res = ik.solve(target_pos, target_rot)      # cold start with restarts
    res = ik.track(next_pos, next_rot, res.q)   # one control tick, warm start
"""

from telesdm.kinematics.dls import DampedLeastSquaresIK, DLSConfig
from telesdm.kinematics.errors import InvalidInputError, KinematicsError, ModelError
from telesdm.kinematics.feedback import PHANTOM_DESKTOP_MAX_FORCE_N, force_feedback
from telesdm.kinematics.ik import GDConfig, GradientDescentIK
from telesdm.kinematics.mapping import (
    PHANTOM_TO_ROBOT,
    MappingConfig,
    StylusMapping,
    StylusWorkspace,
)
from telesdm.kinematics.model import RobotModel
from telesdm.kinematics.rotations import matrix_to_quat, quat_to_matrix, rotation_angle
from telesdm.kinematics.solver import IKResult, IKSolver

__all__ = [
    "PHANTOM_DESKTOP_MAX_FORCE_N",
    "PHANTOM_TO_ROBOT",
    "DLSConfig",
    "DampedLeastSquaresIK",
    "GDConfig",
    "GradientDescentIK",
    "IKResult",
    "IKSolver",
    "InvalidInputError",
    "KinematicsError",
    "MappingConfig",
    "ModelError",
    "RobotModel",
    "StylusMapping",
    "StylusWorkspace",
    "force_feedback",
    "matrix_to_quat",
    "quat_to_matrix",
    "rotation_angle",
]
