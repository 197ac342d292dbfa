"""Contact detection: touching each task's object from its required side is reported with that
side; touching it from another side is reported with the other side and completes no task.

The arm is driven over Zenoh in lockstep, along a straight approach computed with the
kinematics library's damped-least-squares IK (tool axis along the approach direction).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from telesdm.kinematics import DampedLeastSquaresIK, RobotModel
from telesdm.protocol import ArmState
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from tests.support import free_port
from tests.support.processes import server_process

SCENE = Scene.load()
# A reachable side other than the required one, per object.
OTHER_SIDE = {
    "top_object": "left",
    "left_object": "top",
    "right_object": "top",
    "bottom_object": "front",
}


@dataclass
class Arm:
    link: RobotLink
    ik: DampedLeastSquaresIK
    home: np.ndarray

    def move_to(self, q: np.ndarray, tol: float = 2e-3, max_steps: int = 800) -> ArmState:
        for _ in range(max_steps):
            st = self.link.step(q, timeout_s=2.0)
            if np.max(np.abs(st.q - q)) < tol:
                return st
        raise AssertionError(f"arm did not reach {q} (at {st.q})")

    def touch(self, point: np.ndarray, direction: np.ndarray) -> list[tuple[str, str]]:
        """Approach ``point`` along ``direction`` from 6 cm away to 1.5 cm inside; return
        the (touched, side) of every state on the way; then retreat home."""
        rot = _frame_with_z(direction)
        pre = self.ik.solve(point - 0.06 * direction, rot, q_init=self.home)
        assert pre.converged, (point, direction, pre.pos_err_m, pre.rot_err_rad)
        self.move_to(pre.q)
        seen, q = [], pre.q
        for s in np.linspace(-0.06, 0.015, 26):
            q = self.ik.solve(point + s * direction, rot, q_init=q).q  # warm: first try converges
            for _ in range(3):
                st = self.link.step(q)
                seen.append((st.touched, st.side))
        self.move_to(pre.q, tol=5e-3)
        self.move_to(self.home, tol=5e-3)
        return seen


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose z axis (the tool axis) is ``z``."""
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@pytest.fixture(scope="module")
def arm() -> Iterator[Arm]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        # No age check: on a loaded machine a command can arrive 0.5 s later than the fastest
        # and be refused as stale (the step then waits in vain); ages are not tested here.
        server_process(endpoint, "--lockstep", "--max-command-age-ms", "0"),
        open_session(BusConfig(connect=(endpoint,))) as session,
        RobotLink(session, client_id="toucher") as link,
    ):
        assert link.acquire(duration_ms=10_000).granted
        yield Arm(link, DampedLeastSquaresIK(RobotModel.pa10()), link.info().q_home)


def test_free_motion_touches_nothing(arm: Arm) -> None:
    st = arm.move_to(arm.home)
    assert (st.touched, st.side) == ("", "")
    assert np.linalg.norm(st.force) < 1e-6


@pytest.mark.parametrize("task", SCENE.task_names)
def test_touch_from_required_side_is_reported(arm: Arm, task: str) -> None:
    t = SCENE.task(task)
    point, direction = SCENE.touch_point(t)
    seen = arm.touch(point, direction)
    contacts = [c for c in seen if c[0]]
    assert contacts, f"{task}: no contact reported"
    assert set(contacts) == {(t.object, t.side)}, contacts
    assert seen[-1] == (t.object, t.side), "still touching at the deepest point"
    done = {other.name for other in SCENE.tasks if SCENE.task_done(other.name, *contacts[-1])}
    assert done == {task}


@pytest.mark.parametrize("obj", sorted(OTHER_SIDE))
def test_touch_from_another_side_completes_no_task(arm: Arm, obj: str) -> None:
    side = OTHER_SIDE[obj]
    o = SCENE.object(obj)
    n = SCENE.side_direction(side)
    seen = arm.touch(np.asarray(o.center) + o.radius * n, -n)
    contacts = [c for c in seen if c[0]]
    assert contacts and set(contacts) == {(obj, side)}, contacts
    assert not any(SCENE.task_done(t, obj, side) for t in SCENE.task_names)
