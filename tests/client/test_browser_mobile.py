"""The mobile base's page in a real headless browser: the belief panel and a drawn scene."""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from telesdm.client.viewer_mobile import MobileViewer
from telesdm.mobile.layout import ROOMS
from telesdm.mobile.localiser_file import train_rooms
from telesdm.mobile.visits import Sensing
from telesdm.mobile.world import OfficeWorld
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.server.config import ServerConfig
from telesdm.server.localise_service import LocaliseService
from telesdm.server.mobile_base import MobileBaseServer
from telesdm.server.mobile_config import LocaliseConfig, OfficeConfig

pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic"]
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "img" / "mobile_viewer.png"
UPDATE_SCREENSHOT = os.environ.get("TELESDM_UPDATE_SCREENSHOT") == "1"

playwright_api = pytest.importorskip("playwright.sync_api")
image = pytest.importorskip("PIL.Image")
if shutil.which(CHROMIUM) is None:
    pytest.skip("Debian chromium is not installed", allow_module_level=True)


def _drawn(png: bytes) -> tuple[int, int]:
    """Pixels of the scan's red and of anything dark (the base) in the 3-D view: below the
    panel and the notice (160 px), above the axes icon in the corner (60 px)."""
    img = np.asarray(image.open(io.BytesIO(png)).convert("RGB"), dtype=int)[160:-60]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = int(np.count_nonzero((r > 180) & (g < 90) & (b < 90)))
    dark = int(np.count_nonzero(img.max(axis=2) < 90))
    return red, dark


def test_the_page_shows_the_room_belief_and_draws_the_scene(endpoint: str, tmp_path: Path) -> None:
    names = ("Office 1", "Hallway 1")
    with OfficeWorld(seed=0) as world:
        trained = train_rooms(world, Sensing(), [r for r in ROOMS if r.name in names], days=2)
    listen = BusConfig(robot="base", listen=(endpoint,))
    connect = BusConfig(robot="base", connect=(endpoint,))
    office = OfficeConfig(rooms=names, rate_hz=4.0, time_scale=2.0)
    base = MobileBaseServer(ServerConfig(bus=listen, scene=Path("office"), office=office))
    with (
        base,
        open_session(connect) as session,
        LocaliseService(LocaliseConfig(bus=connect), trained, session),
        MobileViewer(session, "base", port=0) as viewer,
        playwright_api.sync_playwright() as pw,
    ):
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 700})
            page.goto(viewer.url, timeout=60_000)
            page.get_by_text("confidence").first.wait_for(timeout=90_000)
            text = page.get_by_text("confidence").first.inner_text()
            assert "true room" in text and any(n in text for n in names), text
            deadline = time.monotonic() + 60.0
            while True:  # the scene fades in: until the scan's red and the base's grey show
                shot = page.screenshot(timeout=60_000)
                red, dark = _drawn(shot)
                if (red > 200 and dark > 50) or time.monotonic() > deadline:
                    break
        finally:
            browser.close()
    assert red > 200 and dark > 50, (red, dark)  # the scan's points and the base, drawn
    (tmp_path / "mobile_viewer.png").write_bytes(shot)
    if UPDATE_SCREENSHOT:
        SCREENSHOT.write_bytes(shot)
