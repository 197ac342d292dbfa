"""The viewer's 3-D scene: the actual arm, the commanded ghost, fixtures, objects, trail, force.

:class:`SceneView` draws the server's scene once -- each task as a label with its name and a
short arrow at its touch point along the approach -- and poses the arm from each
:class:`~telesdm.protocol.ArmState`: the actual joints, the commanded ones (``q_cmd``) as a
translucent ghost, the tool tip's recent path (:class:`ToolTrail`) and the contact force as an
arrow of bounded length (:func:`force_arrow_m`). :func:`framing` is the camera that frames the work cell: every tab
starts there (:func:`frame_camera`) and *Reset view* brings one tab back (:func:`reset_view`).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from telesdm.protocol import ArmState
from telesdm.protocol.scene import Scene

__all__ = [
    "Framing",
    "SceneView",
    "ToolTrail",
    "force_arrow_m",
    "frame_camera",
    "framing",
    "reset_view",
    "task_marks",
]

MARK_M = 0.08
"""Length of the arrow showing each task's approach (its label sits at its start), m."""

VIEW = (-0.65, 0.7, 0.85)
"""Where the first camera looks from, relative to the work cell's centre: behind the arm, on
its left, above -- the way the arm looks, so the robot's left is the screen's left, and both
the front and the left side of the left object are seen. Far enough to the left (the camera
at y = 1.04 m) that the gizmo's arrows stand apart on the screen wherever a task takes the
tool (a grip 70 % along one arrow is >= 30 px from the others at home, 10 and 3 cm in front
of each touch and 30 cm above): seen from (-0.65, 0.2, 0.85) (the camera at y = 0.35 m) the
arrow down and the arrow towards the viewer lay within 3 px of each other in front of the
left object, and a press there took either."""

FOV_DEG = 55.0
"""The first camera's vertical field of view, degrees."""


def force_arrow_m(force_n: float, scale_m_per_n: float, max_m: float) -> float:
    """The force arrow's length for a force of ``force_n`` newtons: ``scale_m_per_n`` metres per
    newton for small forces, never longer than ``max_m`` (``max_m (1 - exp(-k F / max_m))``),
    so an arm pressing on an object draws an arrow of the scene's size, not of metres.

    Example:
        >>> round(force_arrow_m(1.0, 0.01, 0.15), 4), round(force_arrow_m(500.0, 0.01, 0.15), 3)
        (0.0097, 0.15)
    """
    if max_m <= 0 or scale_m_per_n <= 0:
        return 0.0
    return float(max_m * -np.expm1(-scale_m_per_n * max(force_n, 0.0) / max_m))


def task_marks(scene: Scene) -> list[tuple[str, np.ndarray, np.ndarray, str]]:
    """For each task: its name, the approach arrow's start and end (the touch point), shape
    (3,) each, metres, and the viser anchor of its label at the arrow's start.

    The anchor puts the text on the far side of the start from the object as the first camera
    (:data:`VIEW`) sees it: two tasks on one object (front, left) get their texts apart.

    Returns:
        ``[(task, start, touch, label_anchor), ...]`` in the scene's task order.
    """
    right, up = _screen_axes(np.asarray(VIEW, float))
    out = []
    for task in scene.tasks:
        touch, inwards = scene.touch_point(task.name)  # the tool points along ``inwards``
        start = touch - MARK_M * inwards
        out.append((task.name, start, touch, _anchor(-inwards, right, up)))
    return out


def _screen_axes(view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The screen's right and up directions in the world, for a camera at ``view`` from its
    target with z up."""
    forward = -view / np.linalg.norm(view)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return right, np.cross(right, forward)


def _anchor(outwards: np.ndarray, right: np.ndarray, up: np.ndarray) -> str:
    """A label anchor that puts the text where ``outwards`` points on the screen."""
    x, y = float(outwards @ right), float(outwards @ up)
    if abs(y) >= abs(x):
        return "bottom-center" if y > 0 else "top-center"
    return "center-left" if x > 0 else "center-right"


@dataclass(frozen=True)
class Framing:
    """A camera pose that frames the work cell (:func:`framing`): where the camera is, the
    point it looks at, its up direction (world frame, metres) and its vertical field of view,
    radians."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float]
    fov: float


def framing(scene: Scene, base_m: float = 0.4) -> Framing:
    """The camera that frames the work cell: the objects, the fixtures and the arm's base
    (``base_m`` around the origin), seen from the front left, above (:data:`VIEW`), at a
    distance that fits them in the view. Every new tab starts there (:func:`frame_camera`)
    and *Reset view* goes back there (:func:`reset_view`)."""
    pts = [np.asarray(o.center) for o in scene.objects]
    for fx in scene.fixtures:
        half = np.asarray(fx.size) / 2
        pts += [np.asarray(fx.center) - half, np.asarray(fx.center) + half]
    pts += [np.array([-base_m, -base_m, 0.0]), np.array([base_m, base_m, base_m])]
    lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo) / 2)
    view = np.asarray(VIEW, float) / np.linalg.norm(VIEW)
    fov = float(np.radians(FOV_DEG))
    eye = centre + radius / np.sin(fov / 2) * 0.8 * view
    return Framing(_xyz(eye), _xyz(centre), (0.0, 0.0, 1.0), fov)


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def frame_camera(server: viser.ViserServer, scene: Scene, base_m: float = 0.4) -> Framing:
    """Start every new tab's camera on the work cell (:func:`framing`); the framing."""
    f = framing(scene, base_m)
    cam = server.initial_camera
    cam.fov = f.fov
    cam.up = f.up
    cam.look_at = f.look_at
    cam.position = f.position
    return f


def reset_view(client: viser.ClientHandle, f: Framing) -> None:
    """Put one tab's camera (``client``, a viser client) back on the framing ``f``: the
    other tabs keep theirs."""
    cam = client.camera
    with client.atomic():
        cam.up_direction = f.up
        cam.fov = f.fov
        cam.position = f.position  # viser moves the look-at with it: set the look-at after
        cam.look_at = f.look_at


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
        force_scale_m_per_n: Length of the force arrow per newton for small forces, metres.
        force_max_m: The force arrow's longest length, metres (:func:`force_arrow_m`).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        urdf_file: Path,
        scene: Scene,
        trail_s: float,
        force_scale_m_per_n: float,
        force_max_m: float = 0.15,
    ) -> None:
        self.server = server
        self.force_scale_m_per_n = force_scale_m_per_n
        self.force_max_m = force_max_m
        urdf = yourdfpy.URDF.load(str(urdf_file))
        ghost = yourdfpy.URDF.load(str(urdf_file))
        self.arm = ViserUrdf(server, urdf, root_node_name="/arm")
        self.ghost = ViserUrdf(
            server, ghost, root_node_name="/ghost", mesh_color_override=(0.3, 0.6, 1.0, 0.3)
        )
        self.trail = ToolTrail(trail_s)
        self._force_shown = False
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
        for name, start, touch, anchor in task_marks(scene):
            obj = scene.object(scene.task(name).object)
            sc.add_arrows(
                f"/tasks/{name}/approach",
                np.array([[start, touch]]),
                colors=_rgb(obj.rgba),
                shaft_radius=0.004,
                head_radius=0.012,
                head_length=0.025,
            )
            sc.add_label(f"/tasks/{name}/label", name, position=start, anchor=anchor)  # type: ignore[arg-type]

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
        magnitude = float(np.linalg.norm(force))
        if magnitude > 1e-3:
            length = force_arrow_m(magnitude, self.force_scale_m_per_n, self.force_max_m)
            tip = tool + length * force / magnitude
            sc.add_arrows(
                "/force",
                np.array([[tool, tip]]),
                colors=(220, 30, 30),
                shaft_radius=0.005,
                head_radius=0.014,
                head_length=min(0.03, 0.4 * length),
            )
            self._force_shown = True
        elif self._force_shown:
            sc.add_arrows("/force", np.zeros((1, 2, 3)), colors=(220, 30, 30), visible=False)
            self._force_shown = False


def _rgb(rgba: tuple[float, ...]) -> tuple[int, int, int]:
    return (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))
