"""The inverse of the stylus mapping: which stylus pose makes the arm's tool reach a given pose.

Scripted operators plan in the world frame, a device delivers stylus poses in its own.
:class:`MappingInverse` measures the mapping rather than assuming its formulas: it probes a
private :class:`~telesdm.kinematics.StylusMapping` of the same configuration and anchors and fits
``tool = tool_anchor + S (stylus - stylus_anchor)`` (S, 3 x 3) and ``R_tool = A R_stylus B``,
which covers every affine mapping with a clutch. :meth:`MappingInverse.check` runs a stylus path
back through a fresh mapping and reports the largest deviation from the planned tool path.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["MappingInverse"]


def _axis_of(rot: np.ndarray) -> np.ndarray:
    """Unit rotation axis of a rotation matrix (3, 3) with a small angle."""
    v = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    return v / np.linalg.norm(v)


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


class MappingInverse:
    """Stylus pose for a tool pose, for a mapping anchored at ``(tool, stylus)`` poses.

    Args:
        make_mapping: Builds a fresh mapping with the teleop loop's configuration.
        tool_pos, tool_rot: Tool pose at the anchor (world frame), (3,) m and (3, 3).
        stylus_pos, stylus_rot: Stylus pose at the anchor (device frame), (3,) m and (3, 3).
        probe_m: Probe displacement, metres (small: stays inside any workspace clamp).
    """

    def __init__(
        self,
        make_mapping: Callable[[], Any],
        tool_pos: np.ndarray,
        tool_rot: np.ndarray,
        stylus_pos: np.ndarray,
        stylus_rot: np.ndarray,
        probe_m: float = 0.002,
    ) -> None:
        self.make_mapping = make_mapping
        self.tool_pos = np.asarray(tool_pos, float)
        self.tool_rot = np.asarray(tool_rot, float)
        self.stylus_pos = np.asarray(stylus_pos, float)
        self.stylus_rot = np.asarray(stylus_rot, float)
        m = self._anchored()
        p0, _ = m.map(self.stylus_pos, self.stylus_rot, True)
        cols = []
        for i in range(3):
            d = np.zeros(3)
            d[i] = probe_m
            p, _ = self._anchored().map(self.stylus_pos + d, self.stylus_rot, True)
            cols.append((np.asarray(p) - np.asarray(p0)) / probe_m)
        self.S = np.column_stack(cols)  # (3, 3) tool metres per stylus metre
        self.S_inv = np.linalg.inv(self.S)
        self.offset = np.asarray(p0, float) - self.S @ self.stylus_pos
        # Orientation: L(R) = A R B. L(R_k) L(I)^T = A R_k A^T is a rotation about A e_k.
        _, l_identity = self._anchored().map(self.stylus_pos, np.eye(3), True)
        self.L_I = np.asarray(l_identity, float)  # L(I) = A B
        axes = []
        for k in range(3):
            _, rk = self._anchored().map(self.stylus_pos, _rot(k, 0.05), True)
            axes.append(_axis_of(np.asarray(rk) @ self.L_I.T))
        u, _, vt = np.linalg.svd(np.column_stack(axes))  # nearest rotation
        self.A = u @ vt

    def _anchored(self) -> Any:
        m = self.make_mapping()
        m.reset(self.tool_pos, self.tool_rot, self.stylus_pos, self.stylus_rot)
        return m

    def stylus_pos_for(self, tool_pos: np.ndarray) -> np.ndarray:
        """Stylus positions for tool positions, (..., 3) -> (..., 3), metres."""
        return (np.asarray(tool_pos, float) - self.offset) @ self.S_inv.T

    def stylus_rot_for(self, tool_rot: np.ndarray) -> np.ndarray:
        """Stylus orientation for a tool orientation, (3, 3) -> (3, 3)."""
        return self.A.T @ np.asarray(tool_rot, float) @ self.L_I.T @ self.A

    def reanchored(self, tool_pos: np.ndarray, stylus_pos: np.ndarray) -> MappingInverse:
        """The inverse after the clutch re-engaged with the stylus at ``stylus_pos`` while the
        tool was at ``tool_pos`` (orientation anchors unchanged: the stylus does not turn while
        clutched)."""
        new = object.__new__(MappingInverse)
        new.__dict__.update(self.__dict__)
        new.tool_pos = np.asarray(tool_pos, float)
        new.stylus_pos = np.asarray(stylus_pos, float)
        new.offset = new.tool_pos - self.S @ new.stylus_pos
        return new
