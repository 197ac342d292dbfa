"""Force feedback of the position-position teleoperation architecture (thesis Sect. 4.2.3).

The operator feels the Cartesian error between where the arm was commanded to go and where it
is: a spring of stiffness ``gain_n_per_m`` pulling the stylus towards the actual tool
position, clamped to the device's maximum force (PHANToM Desktop: 7.9 N).

>>> force_feedback([0.5, 0.0, 0.3], [0.5, 0.0, 0.29], gain_n_per_m=200.0)
array([ 0.,  0., -2.])
"""

from __future__ import annotations

import numpy as np

from telesdm.kinematics.errors import InvalidInputError
from telesdm.kinematics.model import check_vector

__all__ = ["PHANTOM_DESKTOP_MAX_FORCE_N", "force_feedback"]

PHANTOM_DESKTOP_MAX_FORCE_N = 7.9
"""Maximum exertable force of a PHANToM Desktop, N."""


def force_feedback(
    commanded_pos: np.ndarray,
    actual_pos: np.ndarray,
    gain_n_per_m: float = 200.0,
    max_force_n: float = PHANTOM_DESKTOP_MAX_FORCE_N,
    deadband_m: float = 0.0,
) -> np.ndarray:
    """Force on the stylus from the commanded-minus-actual tool position error.

    ``F = gain * (actual - commanded)`` reduced by a dead band and clamped in magnitude to
    ``max_force_n`` (the direction is kept). The force is expressed in the frame of the two
    positions (the robot base frame); rotate it into the device frame with
    :meth:`telesdm.kinematics.StylusMapping.to_device`.

    Args:
        commanded_pos: Commanded tool position, array of shape (3,), m.
        actual_pos: Actual tool position, array of shape (3,), m.
        gain_n_per_m: Stiffness, N/m (>= 0).
        max_force_n: Magnitude limit, N (>= 0).
        deadband_m: Errors up to this length give no force, m (>= 0).

    Returns:
        Force, array of shape (3,), N.

    Raises:
        InvalidInputError: wrong shape, NaN/inf, or a negative gain/limit/dead band.
    """
    commanded = check_vector("commanded_pos", commanded_pos, 3)
    actual = check_vector("actual_pos", actual_pos, 3)
    for name, value in (
        ("gain_n_per_m", gain_n_per_m),
        ("max_force_n", max_force_n),
        ("deadband_m", deadband_m),
    ):
        if not (np.isfinite(value) and value >= 0.0):
            raise InvalidInputError(name, (), (), f"must be finite and >= 0, got {value}")
    error = actual - commanded  # (3,) m
    dist = float(np.linalg.norm(error))
    if dist <= deadband_m:
        return np.zeros(3)
    force = gain_n_per_m * (dist - deadband_m) / dist * error  # (3,) N
    magnitude = float(np.linalg.norm(force))
    if magnitude > max_force_n:
        force *= max_force_n / magnitude
    return force
