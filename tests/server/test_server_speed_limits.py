"""The arm itself keeps its speed and joint limits (thesis Table 4.1), not only its setpoint.

Every joint is stepped by a radian each way and driven into both of its limits; its speed is
measured at the physics rate (pybullet's joint velocity and the change of angle per step) and
must stay within 1.05 v_max, its angle within the limits. Through a server, the states of a
lockstep and of a real-time server say the same.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import numpy as np
import pytest

from telesdm.protocol import ArmState, RobotInfo, Scene
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer
from telesdm.server.sim import ArmSim

SPEED_BOUND = 1.05  # x v_max


@pytest.fixture(scope="module")
def sim() -> Iterator[ArmSim]:
    sim = ArmSim(Scene.load())
    yield sim
    sim.close()


def _goals(sim: ArmSim) -> list[tuple[str, np.ndarray]]:
    """A step of one radian each way for every joint (where it stays inside the limits), and
    a target past each limit (clamped onto it)."""
    lim, home = sim.limits, sim.q_home
    goals = []
    for j, name in enumerate(sim.joint_names):
        for label, value in (
            ("+1 rad", home[j] + 1.0),
            ("-1 rad", home[j] - 1.0),
            ("past q_max", lim.q_max[j] + 1.0),
            ("past q_min", lim.q_min[j] - 1.0),
        ):
            if label.endswith("rad") and not lim.q_min[j] < value < lim.q_max[j]:
                continue
            goal = home.copy()
            goal[j] = value
            goals.append((f"{name} {label}", goal))
    return goals


def test_every_joint_keeps_its_speed_and_limits_at_physics_rate(sim: ArmSim) -> None:
    lim = sim.limits
    worst_speed = np.zeros(sim.n_joints)  # x v_max
    worst_past = 0.0  # rad past a limit (negative: inside)
    for label, goal in _goals(sim):
        sim.reset()
        sim.set_goal(goal)
        q_prev = sim.read().q
        for _ in range(round(3.0 / sim.dt)):  # 3 s of simulated time, step by step
            sim.step(1)
            r = sim.read()
            speed = np.maximum(np.abs(r.dq), np.abs(r.q - q_prev) / sim.dt) / lim.v_max
            past = max((r.q - lim.q_max).max(), (lim.q_min - r.q).max())
            assert speed.max() <= SPEED_BOUND, (
                label,
                dict(zip(sim.joint_names, speed, strict=True)),
            )
            assert past <= 0.0, (label, f"{past * 1e3:.4f} mrad past a limit", r.q)
            worst_speed = np.maximum(worst_speed, speed)
            worst_past = max(worst_past, past)
            q_prev = r.q
    # Each joint did run at its top speed: the bound is not met by a slow arm.
    assert worst_speed.min() > 0.95, dict(zip(sim.joint_names, worst_speed, strict=True))


def test_a_one_radian_step_ends_on_its_target(sim: ArmSim) -> None:
    """Braking in time: the elbow E1 overshot a 1 rad step by 32 mrad when only its setpoint
    was limited."""
    home = sim.q_home
    for j in range(sim.n_joints):
        goal = home.copy()
        goal[j] += 1.0 if home[j] + 1.0 < sim.limits.q_max[j] - 0.1 else -1.0
        if j in (1, 2):  # S2 forward and E1 down press the arm on its scene: go the other way
            goal[j] = home[j] - 1.0 if j == 1 else home[j] + 1.0
        sim.reset()
        sim.set_goal(goal)
        direction = np.sign(goal[j] - home[j])
        overshoot = 0.0
        for _ in range(round(3.0 / sim.dt)):
            sim.step(1)
            overshoot = max(overshoot, direction * (sim.read().q[j] - goal[j]))
        assert overshoot < 2e-3, (sim.joint_names[j], f"{overshoot * 1e3:.2f} mrad past")
        assert abs(sim.read().q[j] - goal[j]) < 1e-4


def test_a_hold_stops_the_setpoint_and_the_arm_within_its_limits(sim: ArmSim) -> None:
    """The watchdog's hold mid-motion towards a limit: the arm brakes, never past it."""
    lim = sim.limits
    for j in range(sim.n_joints):
        sim.reset()
        goal = sim.q_home.copy()
        goal[j] = lim.q_max[j]
        sim.set_goal(goal)
        while sim.read().setpoint[j] < lim.q_max[j] - 0.01:  # close to the limit, still moving
            sim.step(1)
        sim.hold()
        for _ in range(500):
            sim.step(1)
            r = sim.read()
            assert r.q[j] <= lim.q_max[j], (sim.joint_names[j], r.q[j] - lim.q_max[j])
            assert abs(r.dq[j]) <= SPEED_BOUND * lim.v_max[j]
        assert abs(r.dq[j]) < 1e-3, "the arm has stopped"


def _top_speed(states: list[ArmState], info: RobotInfo, period_s: float | None) -> float:
    """Check every state against the speed bound and the limits; returns the top speed seen
    (x v_max). With ``period_s`` (lockstep: each command advances one period), the change of
    angle between the states of consecutive commands is checked too."""
    top = 0.0
    for prev, st in itertools.pairwise(states):
        speed = np.abs(st.dq) / info.v_max
        assert speed.max() <= SPEED_BOUND, (st.seq, speed)
        assert np.all(st.q >= info.q_min - 1e-6) and np.all(st.q <= info.q_max + 1e-6), st.q
        if period_s is not None and st.cmd_seq == prev.cmd_seq + 1:
            step = np.abs(st.q - prev.q) / period_s / info.v_max
            assert step.max() <= SPEED_BOUND, (st.cmd_seq, step)
        top = max(top, float(speed.max()))
    return top


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "real-time"])
def test_the_states_of_a_server_keep_the_limits(
    bus_pair: tuple[BusConfig, BusConfig], lockstep: bool
) -> None:
    server_bus, client_bus = bus_pair
    cfg = ServerConfig(bus=server_bus, lockstep=lockstep, rate_hz=100.0)
    with (
        RobotServer(cfg),
        open_session(client_bus) as session,
        RobotLink(session, client_id="stepper") as link,
    ):
        assert link.wait_for_server(10.0)
        info = link.info()
        states: list[ArmState] = []
        link.on_state(states.append)
        assert link.acquire(duration_ms=5000).granted
        goal = np.asarray(info.q_home, dtype=np.float64).copy()
        goal[[0, 3, 4, 5]] += 1.0  # S1 and the wrist, towards E2's limit after 1 rad
        goal[3] = info.q_max[3] + 1.0  # clamped onto the limit
        if lockstep:
            for _ in range(300):  # 3 s of simulated time
                link.step(goal, timeout_s=2.0)
        else:
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                link.send(goal)
                time.sleep(0.05)
        link.release()
    ours = [st for st in states if st.controller == "stepper"]
    assert len(ours) > 100
    top = _top_speed(ours, info, 1.0 / cfg.rate_hz if lockstep else None)
    assert top > 0.9, "the arm ran at its top speed"
