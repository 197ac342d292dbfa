"""Force feedback on the stylus: commanded minus actual tool position, zero unless the arm follows.

The thesis' position-position architecture: the stylus is pulled towards where the arm actually
is (``telesdm.kinematics.force_feedback``: gain, limit), rotated into the device frame. On every
path where the arm does not follow the stylus the loop zeroes it, so no force stays on a stylus
nobody holds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from telesdm.client.devices.base import StylusDevice
from telesdm.kinematics import force_feedback

__all__ = ["ForceFeedback"]


class ForceFeedback:
    """Renders the force of one teleop loop on its device.

    Args:
        gain_n_per_m: Force per metre of commanded - actual tool position, N/m.
        max_force_n: Largest force rendered, N.

    Attributes:
        force: The force rendered last, world frame, shape (3,), N.
    """

    def __init__(self, gain_n_per_m: float, max_force_n: float) -> None:
        self.gain_n_per_m = gain_n_per_m
        self.max_force_n = max_force_n
        self.force = np.zeros(3)

    def render(
        self,
        device: StylusDevice,
        tool_cmd: np.ndarray | None,
        tool_pos: np.ndarray | None,
        mapping: Any,
    ) -> None:
        """Push the stylus towards the actual tool.

        Args:
            device: The stylus device.
            tool_cmd: Commanded tool position, shape (3,), metres (``None``: zero force).
            tool_pos: Actual tool position, shape (3,), metres (``None``: zero force).
            mapping: The stylus mapping; its ``to_device`` (if any) rotates the force into the
                device frame.
        """
        if tool_cmd is None or tool_pos is None:
            self.zero(device)
            return
        self.force = force_feedback(
            tool_cmd,
            np.asarray(tool_pos, float),
            gain_n_per_m=self.gain_n_per_m,
            max_force_n=self.max_force_n,
        )
        to_device = getattr(mapping, "to_device", None)
        f_dev = to_device(self.force) if to_device is not None else self.force
        device.send_feedback(np.asarray(f_dev, float))

    def zero(self, device: StylusDevice, force: bool = False) -> None:
        """Stop rendering a force (sent only when one is rendered, or with ``force``)."""
        if force or self.force.any() or device.last_force.any():
            self.force = np.zeros(3)
            if device.is_connected:
                device.send_feedback(self.force)
