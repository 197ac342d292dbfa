"""The viewer's 3-D scene: the actual arm, the commanded ghost, fixtures, objects, trail, force.

:class:`SceneView` draws the server's scene once and poses the arm from each
:class:`~telesdm.protocol.ArmState`: the actual joints, the commanded ones (``q_cmd``) as a
translucent ghost, the tool tip's recent path (:class:`ToolTrail`) and the contact force.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from telesdm.protocol import ArmState
from telesdm.protocol.scene import Scene

__all__ = ["SceneView", "ToolTrail"]


class ToolTrail:
    """The tool tip's recent path: points at least ``min_step_m`` apart, none older than
    ``span_s`` (the newest point is always kept).

    Args:
        span_s: How far back the trail reaches, seconds.
        min_step_m: Smallest distance between two points, metres.
        max_points: Bound on the points kept (memory), whatever the motion.

    Example:
        >>> trail = ToolTrail(span_s=1.0)
        >>> trail.add(0.0, np.zeros(3)), trail.add(0.5, np.array([0.01, 0.0, 0.0]))
        (True, True)
        >>> trail.add(2.0, np.array([0.01, 0.0, 0.0])), len(trail)  # the first is too old
        (True, 1)
    """

    def __init__(self, span_s: float, min_step_m: float = 0.002, max_points: int = 10_000):
        self.span_s = span_s
        self.min_step_m = min_step_m
        self._pts: deque[tuple[float, np.ndarray]] = deque(maxlen=max_points)

    def __len__(self) -> int:
        return len(self._pts)

    def add(self, t: float, pos: np.ndarray) -> bool:
        """Offer the tool position ``pos`` (3,), metres, at time ``t``, seconds.

        Returns:
            Whether the trail changed (a point added or one dropped).
        """
        changed = False
        if not self._pts or np.linalg.norm(self._pts[-1][1] - pos) > self.min_step_m:
            self._pts.append((t, np.asarray(pos, float).copy()))
            changed = True
        while len(self._pts) > 1 and self._pts[0][0] < t - self.span_s:
            self._pts.popleft()
            changed = True
        return changed

    @property
    def points(self) -> np.ndarray:
        """The points, oldest first, array of shape (n_points, 3), metres."""
        return np.asarray([p for _, p in self._pts]).reshape(-1, 3)


class SceneView:
    """The scene of one viser server.

    Args:
        server: The viser server to draw in.
        urdf_file: The robot's URDF.
        scene: The fixtures and objects to show.
        trail_s: The trail shows the last this many seconds.
        force_scale_m_per_n: Length of the force line per newton, metres.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        urdf_file: Path,
        scene: Scene,
        trail_s: float,
        force_scale_m_per_n: float,
    ) -> None:
        self.server = server
        self.force_scale_m_per_n = force_scale_m_per_n
        urdf = yourdfpy.URDF.load(str(urdf_file))
        ghost = yourdfpy.URDF.load(str(urdf_file))
        self.arm = ViserUrdf(server, urdf, root_node_name="/arm")
        self.ghost = ViserUrdf(
            server, ghost, root_node_name="/ghost", mesh_color_override=(0.3, 0.6, 1.0, 0.3)
        )
        self.trail = ToolTrail(trail_s)
        self._add_scene(scene)

    def _add_scene(self, scene: Scene) -> None:
        sc = self.server.scene
        sc.add_grid("/floor", width=3.0, height=3.0, position=(0.5, 0.0, scene.floor_z))
        for fx in scene.fixtures:
            sc.add_box(
                f"/scene/{fx.name}", color=_rgb(fx.rgba), dimensions=fx.size, position=fx.center
            )
        for obj in scene.objects:
            sc.add_icosphere(
                f"/scene/{obj.name}",
                radius=obj.radius,
                color=_rgb(obj.rgba),
                position=obj.center,
            )
            sc.add_label(
                f"/scene/{obj.name}/label", obj.name, position=(0.0, 0.0, obj.radius + 0.03)
            )

    def show(self, st: ArmState) -> None:
        """Pose the arm and the ghost, extend the trail and draw the force (call it inside
        ``server.atomic()`` to send it as one update)."""
        sc = self.server.scene
        tool = np.asarray(st.tool_pos, float)
        self.arm.update_cfg(np.asarray(st.q, float))
        self.ghost.update_cfg(np.asarray(st.q_cmd, float))
        if self.trail.add(time.monotonic(), tool):
            pts = self.trail.points
            if len(pts) >= 2:
                seg = np.stack([pts[:-1], pts[1:]], axis=1)  # (n - 1, 2, 3)
                sc.add_line_segments("/trail", seg, colors=(255, 140, 0), thickness=0.004)
            else:  # the arm stood still for trail_s: nothing to draw
                sc.add_line_segments(
                    "/trail", np.zeros((1, 2, 3)), colors=(255, 140, 0), visible=False
                )
        force = np.asarray(st.force, float)
        tip = tool + self.force_scale_m_per_n * force
        sc.add_line_segments(
            "/force",
            np.array([[tool, tip]]),
            colors=(220, 30, 30),
            thickness=0.008,
            visible=bool(np.linalg.norm(force) > 1e-3),
        )


def _rgb(rgba: tuple[float, ...]) -> tuple[int, int, int]:
    return (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))
