"""Smoke test: a RobotServer and a RobotLink over real Zenoh on loopback, both modes."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from telesdm.server.config import DEFAULT_Q_HOME, ServerConfig
from telesdm.server.robot import RobotServer
from tests.support import free_port


@pytest.mark.parametrize("lockstep", [True, False])
def test_link_drives_server(bus_pair: tuple[BusConfig, BusConfig], lockstep: bool) -> None:
    server_bus, client_bus = bus_pair
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=lockstep)),
        open_session(client_bus) as session,
        RobotLink(session, client_id="op-smoke") as link,
    ):
        assert link.wait_for_server(5.0)
        info = link.info()
        assert info.joint_names == ["S1", "S2", "E1", "E2", "W1", "W2"]
        assert "<robot" in info.urdf and info.scene["tasks"]
        assert link.acquire().granted and link.holds_lease
        q = info.q_home.copy()
        for _ in range(50):
            q[0] += 0.002
            st = link.step(q, timeout_s=2.0)
        assert st.controller == "op-smoke" and st.mode == "teleop"
        np.testing.assert_allclose(st.q_cmd, q, atol=1e-6)
        if lockstep:
            # One control period (10 ms) per command at 1 rad/s: the arm keeps up.
            assert abs(st.q[0] - q[0]) < 1e-3
        assert link.health().counters["accepted"] == 50
        link.release()
        assert not link.holds_lease
        st = link.wait_state(timeout_s=1.0)
        assert st is not None and st.mode == "idle" and st.controller == ""


def test_server_on_shared_session(endpoint: str) -> None:
    """The demo runs server and clients on one session."""
    with open_session(BusConfig(listen=(endpoint,))) as session:
        with RobotServer(ServerConfig(lockstep=True), session=session) as server:
            with RobotLink(session, client_id="op-shared") as link:
                assert link.wait_for_server(5.0)
                assert link.acquire().granted
                st = link.step(link.info().q_home, timeout_s=2.0)
                assert st.cmd_seq == 1
            assert server.running
        assert not session.is_closed()


def test_info_scene_rebuilds_the_scene(bus_pair: tuple[BusConfig, BusConfig]) -> None:
    server_bus, client_bus = bus_pair
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=True)) as server,
        open_session(client_bus) as session,
        RobotLink(session) as link,
    ):
        info = link.info(timeout_s=5.0)
        assert Scene.from_dict(info.scene) == server.scene
        np.testing.assert_allclose(info.q_home, server.sim.q_home, atol=1e-6)
        assert info.state_rate_hz == 100.0


def _lockstep_run(endpoint: str, targets: np.ndarray) -> np.ndarray:
    with (
        RobotServer(ServerConfig(bus=BusConfig(listen=(endpoint,)), lockstep=True)),
        open_session(BusConfig(connect=(endpoint,))) as session,
        RobotLink(session, client_id="det") as link,
    ):
        assert link.acquire().granted
        return np.array([np.concatenate([st.q, st.dq, st.tau]) for st in map(link.step, targets)])


def test_lockstep_is_deterministic() -> None:
    rng = np.random.default_rng(0)
    home = np.array(DEFAULT_Q_HOME)
    targets = home + np.cumsum(rng.normal(0, 0.01, (60, 6)), axis=0)
    a = _lockstep_run(f"tcp/127.0.0.1:{free_port()}", targets)
    b = _lockstep_run(f"tcp/127.0.0.1:{free_port()}", targets)
    assert np.abs(a[:, :6] - DEFAULT_Q_HOME).max() > 0.01, "the arm moved"
    np.testing.assert_array_equal(a, b)


def test_reset_teleports_home(bus_pair: tuple[BusConfig, BusConfig]) -> None:
    server_bus, client_bus = bus_pair
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=True)) as server,
        open_session(client_bus) as session,
        RobotLink(session, client_id="op-reset") as link,
    ):
        assert link.acquire().granted
        home = link.info().q_home
        for _ in range(20):
            st = link.step(home + 0.1)
        assert np.abs(st.q - home).max() > 0.09
        server.reset()
        st = link.wait_state(timeout_s=1.0)
        assert st is not None
        np.testing.assert_allclose(st.q, home, atol=1e-6)
        np.testing.assert_allclose(st.q_cmd, home, atol=1e-6)
        np.testing.assert_allclose(server.joint_positions(), home, atol=1e-6)


def test_switch_interval_is_set_while_running_and_restored(
    bus_pair: tuple[BusConfig, BusConfig],
) -> None:
    before = sys.getswitchinterval()
    cfg = ServerConfig(bus=bus_pair[0], lockstep=True, switch_interval_ms=0.5)
    with RobotServer(cfg):
        assert sys.getswitchinterval() == pytest.approx(0.5e-3)
    assert sys.getswitchinterval() == before
    with pytest.raises(ConfigError):
        ServerConfig(switch_interval_ms=-1.0)
