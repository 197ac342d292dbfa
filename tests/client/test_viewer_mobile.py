"""The mobile base's page: the base, its scan and the room belief, fed over a real bus."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.client.viewer_mobile import MobileViewer, belief_markdown, scan_points
from telesdm.mobile.layout import ROOMS
from telesdm.mobile.localiser_file import train_rooms
from telesdm.mobile.visits import Sensing
from telesdm.mobile.world import OfficeWorld
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.mobile import BaseState, LaserScan, RoomBelief
from telesdm.server.config import ServerConfig
from telesdm.server.localise_service import LocaliseService
from telesdm.server.mobile_base import MobileBaseServer
from telesdm.server.mobile_config import LocaliseConfig, OfficeConfig

HEAD = {"robot": "base", "seq": 3, "stamp_ns": 0}


def test_scan_points_start_at_each_scanner_and_leave_out_beams_that_hit_nothing() -> None:
    ranges = np.ones(722, np.float32)
    ranges[5] = 30.0  # nothing hit
    scan = LaserScan(**HEAD, ranges=ranges, heading_deg=0.0)
    pose = BaseState(**HEAD, x_m=2.0, y_m=1.0, heading_deg=90.0)
    pts = scan_points(scan, pose)
    assert pts.shape == (721, 3)
    # beam 180 of the front scanner points along the heading (+y): from (2, 1.32) on by 1 m
    assert pts[179] == pytest.approx((2.0, 2.32, 0.3), abs=1e-5)  # index 179: beam 5 is gone
    # beam 541 of the back scanner points backwards (-y): from (2, 0.68) by 1 m
    assert pts[540] == pytest.approx((2.0, -0.32, 0.3), abs=1e-5)


def test_the_panel_says_when_the_belief_is_wrong() -> None:
    b = RoomBelief(
        **HEAD,
        scan_seq=3,
        rooms=["Lab 1", "Office 1"],
        belief=np.array([0.6, 0.4]),
        theta=np.array([1.0, 1.5]),
        best="Lab 1",
        confidence=0.33,
    )
    text = belief_markdown(b, "Office 1")
    assert "(wrong)" in text and text.index("Lab 1 ") < text.index("Office 1 ", 30)
    assert "no belief yet" in belief_markdown(None, "")


def test_the_page_draws_the_base_its_scan_and_the_belief(endpoint: str) -> None:
    rooms = [r for r in ROOMS if r.name in ("Office 1", "Hallway 1")]
    with OfficeWorld(seed=0) as world:
        trained = train_rooms(world, Sensing(), rooms, days=2)
    listen = BusConfig(robot="base", listen=(endpoint,))
    connect = BusConfig(robot="base", connect=(endpoint,))
    office = OfficeConfig(rooms=("Office 1", "Hallway 1"), rate_hz=5.0, time_scale=4.0)
    base = MobileBaseServer(ServerConfig(bus=listen, scene=Path("office"), office=office))
    with (
        base,
        open_session(connect) as session,
        LocaliseService(LocaliseConfig(bus=connect), trained, session),
        MobileViewer(session, "base", port=0, refresh_hz=20.0) as viewer,
    ):
        assert viewer.url.startswith("http://127.0.0.1:")
        deadline = time.monotonic() + 30.0
        seen = threading.Event()
        while not seen.wait(0.1) and time.monotonic() < deadline:
            if "confidence" in viewer.panel.content and len(viewer.scan.points) > 100:
                seen.set()
        assert seen.is_set(), viewer.panel.content
        assert viewer.drawn > 0
        x, y, z = viewer.base.position
        assert 0.0 <= x <= 4.0 and -1.1 <= y <= 6.1 and z == pytest.approx(0.5)
        pts = np.asarray(viewer.scan.points)
        assert np.all(np.hypot(pts[:, 0] - x, pts[:, 1] - y) < 30.5)
        assert any(room in viewer.panel.content for room in ("Office 1", "Hallway 1"))
