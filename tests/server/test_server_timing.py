"""Real-time command path: the physics keeps up with the clock off the command path."""

from __future__ import annotations

import time

import numpy as np

from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer
from telesdm.server.sim import ArmSim


def test_read_is_cached_until_the_physics_moves() -> None:
    sim = ArmSim(Scene.load())
    try:
        first = sim.read()
        assert sim.read() is first
        sim.set_goal(sim.q_home + 0.2)
        sim.step(20)
        moved = sim.read()
        assert moved is not first and sim.read() is moved
        assert np.all(np.abs(moved.q - first.q)[:2] > 1e-3)
        q = sim.q_home - 0.1
        sim.reset(q)
        np.testing.assert_allclose(sim.read().q, q, atol=1e-9)
    finally:
        sim.close()


def test_commands_at_the_state_rate_keep_the_physics_current(
    bus_pair: tuple[BusConfig, BusConfig],
) -> None:
    """At 100 Hz a command's catch-up (10 steps) runs on the loop thread just after its state;
    the next command finds the physics at most about one period behind the clock."""
    server_bus, client_bus = bus_pair
    cfg = ServerConfig(bus=server_bus, rate_hz=100.0)
    with (
        RobotServer(cfg) as server,
        open_session(client_bus) as session,
        RobotLink(session, client_id="op-timing") as link,
    ):
        assert link.wait_for_server(5.0)
        info = link.info()
        assert link.acquire().granted
        link.step(info.q_home, timeout_s=2.0)
        goal = info.q_home.copy()
        goal[0] += 0.15  # S1 at 1 rad/s: 0.15 s of motion
        lags, t_start = [], time.perf_counter()
        steps_start = server.sim.steps
        for _ in range(40):
            elapsed_steps = (time.perf_counter() - t_start) * cfg.physics_hz
            lags.append(elapsed_steps - (server.sim.steps - steps_start))
            st = link.step(goal, timeout_s=2.0)
            time.sleep(0.01)
        assert st.cmd_seq == 41 and st.mode == "teleop"
        # No command since the last one is owed more than one period of physics (plus the
        # 10 steps of the command just sent, plus scheduling slack on a loaded machine).
        assert float(np.median(lags)) < 2 * cfg.steps_per_period + 5
        time.sleep(0.05)
        st = link.wait_state(timeout_s=1.0)
        assert st is not None and abs(st.q[0] - goal[0]) < 1e-2
        assert server.counters.get("accepted") == 41
