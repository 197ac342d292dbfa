"""Bring the arm to a pose and to rest before a run (``telesdm record``, ``telesdm operator``, Home).

Every demonstration of Table 7.1 starts at the arm's home pose, and so does every run that the
intention service can recognise (it starts a new trajectory when the arm rests at home). A run
that starts where the last one ended -- touching an object -- would be done before it moved.
:func:`go_home` takes the lease and drives the arm home: the tool backs off the object, then
joint-space moves whose tool path :func:`plan_home` checks against the scene.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from telesdm.client.devices.base import quat_to_matrix
from telesdm.errors import TelesdmError
from telesdm.protocol import ArmState
from telesdm.protocol.scene import Scene

if TYPE_CHECKING:
    from telesdm.client.teleop import TeleopLoop

__all__ = [
    "CLEARANCE_M",
    "at_home",
    "go_home",
    "links_clear",
    "move_to",
    "plan_home",
    "tool_clear",
]

log = logging.getLogger(__name__)

CLEARANCE_M = 0.03
"""How far the tool (tip and flange) must stay from the scene's objects, fixtures and floor, m."""

TOOL_POINTS_M = (0.0, 0.08, 0.16)
"""Points checked along the tool axis, metres back from the tip (the tip, the tool, the wrist)."""

LINK_RADIUS_M = 0.06
"""The arm's links are checked as capsules of this radius around the line of its joints, m."""

HOME_SPEED_RAD_S = 0.5
"""Speed of the fastest joint on a planned way home, rad/s."""

VIAS_M = tuple(
    sorted(
        ((dr, 0.0, dz) for dr in (0.0, -0.15, 0.15, -0.3) for dz in (0.15, 0.0, -0.15, 0.3, -0.3)),
        key=lambda v: abs(v[0]) + abs(v[2]),
    )
)[1:]
"""Via points tried when the direct move home collides, nearest first: offsets from the
backed-off tool, m, as (outwards from the base horizontally, sideways, up) -- up or down, back
towards the base or away from it, or both."""


def tool_clear(scene: Scene, pos: np.ndarray, rot: np.ndarray, clearance_m: float) -> bool:
    """Whether the tool of tip ``pos`` (3,) m and rotation ``rot`` (3, 3) keeps ``clearance_m``
    from every object (sphere), fixture (box) and the floor."""
    pts = [np.asarray(pos) - d * np.asarray(rot)[:, 2] for d in TOOL_POINTS_M]
    for p in pts:
        if p[2] < scene.floor_z + clearance_m:
            return False
        for obj in scene.objects:
            if np.linalg.norm(p - np.asarray(obj.center)) < obj.radius + clearance_m:
                return False
        for fx in scene.fixtures:
            half = np.asarray(fx.size) / 2 + clearance_m
            if np.all(np.abs(p - np.asarray(fx.center)) < half):
                return False
    return True


def _away(scene: Scene, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """The unit direction that backs the tool tip at ``pos`` off: away from the centre of an
    object it touches (or nearly: within 3 cm of its surface), else back along the tool."""
    for obj in scene.objects:
        out = pos - np.asarray(obj.center)
        dist = float(np.linalg.norm(out))
        if 1e-9 < dist < obj.radius + 0.03:
            return out / dist
    return -np.asarray(rot)[:, 2]


def links_clear(model: Any, scene: Scene, q: np.ndarray, clearance_m: float) -> bool:
    """Whether the arm's links at ``q`` (capsules of :data:`LINK_RADIUS_M` along the line of its
    joints, from the shoulder to the wrist) keep ``clearance_m`` from the scene's objects."""
    return bool(_link_gaps(model, scene, np.asarray(q, float)[None]).min() >= clearance_m)


def _link_gaps(model: Any, scene: Scene, qs: np.ndarray) -> np.ndarray:
    """The smallest gap between the links and each object for each of ``qs`` (m, n_joints):
    array of shape (m,), metres (negative: inside)."""
    data = model.pin_model.createData()
    joints = np.empty((len(qs), model.pin_model.njoints - 2, 3))  # (m, n_links + 1, 3) m
    for k, q in enumerate(qs):
        pin.forwardKinematics(model.pin_model, data, q)
        for j in range(2, model.pin_model.njoints):
            joints[k, j - 2] = data.oMi[j].translation
    t = np.linspace(0.0, 1.0, 9)[None, None, :, None]
    pts = joints[:, :-1, None, :] + t * (joints[:, 1:, None, :] - joints[:, :-1, None, :])
    pts = pts.reshape(len(qs), -1, 3)  # (m, n_points, 3): 9 points on every link
    centres = np.asarray([o.center for o in scene.objects])  # (n_objects, 3)
    radii = np.asarray([o.radius for o in scene.objects])  # (n_objects,)
    dist = np.linalg.norm(pts[:, :, None, :] - centres[None, None], axis=-1)  # (m, p, o)
    return (dist - radii - LINK_RADIUS_M).min(axis=(1, 2))


def _segment_clear(
    model: Any,
    scene: Scene,
    qa: np.ndarray,
    qb: np.ndarray,
    margin: float,
    leaving: bool = False,
) -> bool:
    """Whether the straight joint-space move ``qa`` -> ``qb`` keeps the tool and the links
    clear (sampled every 0.02 rad of the largest joint's travel). With ``leaving`` the move may
    start in contact (the arm rests on what it touched) if it moves the links away from it until
    they are clear, and stays clear from there."""
    n = max(2, int(np.ceil(np.max(np.abs(qb - qa)) / 0.02)) + 1)
    qs = qa + np.linspace(0.0, 1.0, n)[:, None] * (qb - qa)  # (n, n_joints) rad
    pos, rot = model.fk_batch(qs)  # (n, 3), (n, 3, 3)
    gaps = _link_gaps(model, scene, qs)  # (n,) m
    clear = [
        bool(g >= margin) and tool_clear(scene, p, r, margin)
        for p, r, g in zip(pos, rot, gaps, strict=True)
    ]
    if leaving and True in clear:
        k = clear.index(True)
        away = bool(np.all(np.diff(gaps[: k + 1]) >= -1e-4))  # never closer on the way out
        return away and all(clear[k:])
    return all(clear)


def plan_home(
    loop: TeleopLoop,
    scene: Scene,
    q_start: np.ndarray,
    q_home: np.ndarray,
    retract_m: float = 0.12,
    clearance_m: float = CLEARANCE_M,
) -> list[np.ndarray]:
    """Joint waypoints from ``q_start`` to ``q_home``, each straight in joint space.

    First the tool backs off ``retract_m`` (out of an object it touches: away from the object's
    centre, else back along its own axis); then, if the direct joint move home would bring the
    tool within ``clearance_m`` of the scene, a via point (:data:`VIAS_M`: above the backed-off
    tool, towards the base, or both) whose two moves are clear. If none is, the direct move is
    kept and a warning says so.

    Returns:
        The waypoints, each of shape (n_joints,), rad; the last is ``q_home``.
    """
    model, ik = loop.model, loop.ik
    q_start, q_home = np.asarray(q_start, float), np.asarray(q_home, float)
    pos, rot = model.fk(q_start)
    way: list[np.ndarray] = []
    q_from = q_start
    if retract_m > 0:
        back = pos + retract_m * _away(scene, pos, rot)
        res = ik.solve(back, rot, q_init=q_start)
        if res.pos_err_m < 0.01:
            way.append(np.asarray(res.q, float))
            q_from, pos = way[-1], back
    if _segment_clear(model, scene, q_from, q_home, clearance_m, leaving=True):
        return [*way, q_home]
    outward = np.array([pos[0], pos[1], 0.0]) / max(float(np.hypot(pos[0], pos[1])), 1e-9)
    side = np.cross([0.0, 0.0, 1.0], outward)
    for dr, ds, dz in VIAS_M:
        offset = dr * outward + ds * side + np.array([0.0, 0.0, dz])
        res = ik.solve(pos + offset, rot, q_init=q_from)
        q_via = np.asarray(res.q, float)
        if (
            res.pos_err_m < 0.01
            and _segment_clear(model, scene, q_from, q_via, clearance_m, leaving=True)
            and _segment_clear(model, scene, q_via, q_home, clearance_m)
        ):
            return [*way, q_via, q_home]
    log.warning("no clear way home found: moving straight (the tool may brush the scene)")
    return [*way, q_home]


def move_to(
    loop: TeleopLoop,
    q_goal: np.ndarray,
    tol_rad: float = 2e-3,
    max_steps: int = 800,
    retract_m: float = 0.12,
    lockstep: bool = True,
    via: Sequence[np.ndarray] = (),
    speed_rad_s: float | None = None,
) -> ArmState:
    """Drive the arm to ``q_goal`` (joint targets; the server limits velocity) and wait until it
    is there and at rest. The loop must hold the lease.

    Without ``via`` the tool first backs off ``retract_m`` along its own axis (out of the object
    it may be touching), so the joint-space move does not sweep through the object; with
    ``via`` (e.g. :func:`plan_home`'s waypoints before the last) the arm passes through those
    instead. With ``speed_rad_s`` every move is a straight line in joint space, its fastest
    joint at that speed (the server's per-joint velocity limit alone would bend it); without,
    each waypoint is sent as it is. In lockstep each command advances the simulation one
    control period; in real time the targets are sent at the loop's rate, ``max_steps`` of
    them at most per waypoint after the line.
    """
    period = 1.0 / loop.cfg.rate_hz

    def command(q: np.ndarray) -> ArmState | None:
        if lockstep:
            return loop.link.step(q, timeout_s=loop.cfg.step_timeout_s)
        t0 = time.monotonic()
        st = loop.link.wait_state(timeout_s=1.0, cmd_seq=loop.link.send(q))
        time.sleep(max(0.0, period - (time.monotonic() - t0)))
        return st

    st = loop.last_state
    vias = [np.asarray(q, float) for q in via]
    if not vias and st is not None and retract_m > 0:
        pos = np.asarray(st.tool_pos, float)
        rot = quat_to_matrix(st.tool_quat)
        res = loop.ik.solve(pos - retract_m * rot[:, 2], rot, q_init=np.asarray(st.q, float))
        if res.pos_err_m < 0.01:
            vias.append(np.asarray(res.q, float))
    for q_via in vias:
        st = _line(command, st, q_via, speed_rad_s, period)
        for _ in range(200):
            st = command(q_via) or st
            if st is not None and float(np.max(np.abs(np.asarray(st.q) - q_via))) < 0.01:
                break
    st = _line(command, st, q_goal, speed_rad_s, period)
    for _ in range(max_steps):
        st = command(q_goal) or st
        if (
            st is not None
            and float(np.max(np.abs(np.asarray(st.q) - q_goal))) < tol_rad
            and float(np.max(np.abs(st.dq))) < 0.05
        ):
            break
    else:
        at = None if st is None else np.round(np.asarray(st.q), 3)
        log.warning("arm did not reach %s (at %s)", np.round(q_goal, 3), at)
    if st is None:
        raise TelesdmError("no state from the robot server while moving the arm")
    loop._accept_state(st)
    return st


def _line(
    command: Any, st: ArmState | None, q_to: np.ndarray, speed: float | None, period: float
) -> ArmState | None:
    """Send targets along the joint-space line from the arm's pose to ``q_to``, the fastest
    joint at ``speed`` rad/s (nothing without a speed or a state)."""
    if speed is None or st is None:
        return st
    q_from = np.asarray(st.q, float)
    n = int(np.ceil(float(np.max(np.abs(q_to - q_from))) / (speed * period)))
    for s in np.linspace(0.0, 1.0, n + 1)[1:]:
        st = command(q_from + s * (q_to - q_from)) or st
    return st


def go_home(
    loop: TeleopLoop,
    q_home: np.ndarray,
    lockstep: bool = False,
    timeout_s: float = 10.0,
    scene: Scene | None = None,
) -> ArmState | None:
    """Take the lease and drive the arm to ``q_home`` and to rest (before
    :meth:`TeleopLoop.begin`, or from the viewer's *Home*).

    With ``scene`` the way home is :func:`plan_home`'s (clear of the scene); without, the tool
    backs off its object and the arm moves straight in joint space.

    Returns the state at home, or ``None`` when another client holds the lease (the arm is
    theirs: nothing is moved, and the loop will watch).

    Raises:
        TelesdmError: No state from the robot server.
    """
    link = loop.link
    if not link.holds_lease:
        rep = link.acquire(loop.cfg.lease_ms, timeout_s=timeout_s)
        if not rep.granted:
            log.warning("not bringing the arm home: the lease is held by %r", rep.holder)
            return None
    q_home = np.asarray(q_home, float)
    # A lockstep server publishes only in answer to commands: the first one aims home already.
    st = link.state() or link.wait_state(timeout_s=0.5)
    if st is None and lockstep:
        st = link.step(q_home, timeout_s=loop.cfg.step_timeout_s)
    if st is None:
        raise TelesdmError(f"no state from robot server {link.robot!r}")
    loop._accept_state(st)
    if scene is None:
        st = move_to(loop, q_home, tol_rad=5e-3, lockstep=lockstep)
    else:
        via = plan_home(loop, scene, np.asarray(st.q, float), q_home)[:-1]
        st = move_to(
            loop, q_home, tol_rad=5e-3, lockstep=lockstep, via=via, speed_rad_s=HOME_SPEED_RAD_S
        )
    if at_home(st, q_home):
        log.info("arm at home")
    return st


def at_home(st: ArmState | None, q_home: np.ndarray, tol_rad: float = 0.02) -> bool:
    """Whether the state's joints are within ``tol_rad`` of ``q_home`` on every joint."""
    return st is not None and float(np.max(np.abs(np.asarray(st.q) - q_home))) <= tol_rad
