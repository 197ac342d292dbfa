"""IntentClient against a real intention service and robot server, each on its own session.

The three sessions only share a loopback endpoint (the server listens, the service and the
client connect), as three processes on one machine would.
"""

from __future__ import annotations

import time

from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.intent_link import IntentClient
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer


def test_estimates_history_and_offer_replies(
    endpoint: str, tmp_path, synthetic_classifier: MultiSDMClassifier
) -> None:
    server_bus, other = BusConfig(listen=(endpoint,)), BusConfig(connect=(endpoint,))
    svc_cfg = IntentConfig(bus=other, memory=tmp_path / "m.tsdm", demos=tmp_path / "demos")
    with (
        RobotServer(ServerConfig(bus=server_bus, lockstep=True)),
        IntentService(svc_cfg, classifier=synthetic_classifier),
        open_session(other) as session,
        IntentClient(session) as intent,
    ):
        deadline = time.monotonic() + 15.0
        while intent.latest is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert intent.latest is not None, "no estimate reached the client by subscription"
        assert intent.latest.classes == list(synthetic_classifier.classes_)
        time.sleep(0.5)  # the service publishes at 20 Hz: its history holds more than 5 now
        history = intent.history(5)
        assert len(history) == 5
        assert [e.seq for e in history] == sorted(e.seq for e in history)
        current = intent.current()
        assert current is not None and current.seq >= history[-1].seq
        # The arm stays home: one trajectory, named by the subscription and the queries alike.
        assert {e.trajectory for e in [intent.latest, *history, current]} == {current.trajectory}
        assert current.trajectory and current.keyframes >= 0
        assert not current.decided and current.reason == "threshold"
        refused = intent.accept()
        assert refused is not None and refused.state == "failed" and "offered" in refused.detail
        idle = intent.cancel()
        assert idle is not None and idle.state == "idle"


def test_no_service_means_no_reply(endpoint: str) -> None:
    with open_session(BusConfig(listen=(endpoint,))) as session, IntentClient(session) as intent:
        assert intent.current(timeout_s=0.3) is None
        assert intent.history(3, timeout_s=0.3) == []
        assert intent.accept(timeout_s=0.3) is None
