"""Shared fixtures: free loopback ports and Zenoh bus configurations for tests.

Every test that opens Zenoh sessions uses its own free port on 127.0.0.1 with multicast
scouting off (see ``telesdm.protocol.bus``), so tests never see each other's traffic.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from telesdm.protocol.bus import BusConfig
from tests.support import free_port


@pytest.fixture
def endpoint() -> str:
    """A fresh ``tcp/127.0.0.1:<port>`` endpoint."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def bus_pair(endpoint: str) -> tuple[BusConfig, BusConfig]:
    """A listening bus config (the server side) and a connecting one, on a fresh port."""
    return BusConfig(listen=(endpoint,)), BusConfig(connect=(endpoint,))


@pytest.fixture(scope="session")
def synthetic_classifier():  # type: ignore[no-untyped-def]
    """A memory of five synthetic six-joint tasks (six demonstrations each), shared by the tests
    that run an intention service (the service learns into a copy: it never changes it)."""
    from telesdm.experiments.synthetic import make_tasks
    from telesdm.intent.classifier import MultiSDMClassifier

    X, y = make_tasks(6, 5, 6, seed=0)
    return MultiSDMClassifier(seed=0).fit(X, list(y))


@pytest.fixture(params=["missing", "file", "empty dir"])
def not_a_data_set(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A ``--data`` path that holds no data set: none there, a file, or an empty folder."""
    data = tmp_path / "typo"
    if request.param == "file":
        data.write_text("x")
    elif request.param == "empty dir":
        data.mkdir()
    return data
