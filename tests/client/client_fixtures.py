"""Helpers shared by the client tests: an in-process robot server and a list-driven device."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar

import numpy as np

from telesdm.client.devices.base import BUTTON_ENABLE, DeviceConfig, StylusDevice, StylusSample
from telesdm.server.bus import BusConfig, open_session


@contextmanager
def robot(lockstep: bool = True, bus: BusConfig | None = None, **server_kw: Any) -> Iterator[Any]:
    """An in-process session with a running :class:`RobotServer` (stopped on exit)."""
    from telesdm.server.app import RobotServer, ServerConfig

    bus = bus or BusConfig()
    session = open_session(bus)
    server = RobotServer(ServerConfig(bus=bus, lockstep=lockstep, **server_kw), session=session)
    try:
        server.start()
        yield session, server
    finally:
        server.stop()
        session.close()


class ListDevice(StylusDevice):
    """A device that plays a given list of samples (``None`` entries: nothing new)."""

    name: ClassVar[str] = "list"

    def __init__(self, samples: list[StylusSample | None]) -> None:
        super().__init__(DeviceConfig())
        self.samples = list(samples)
        self.forces: list[np.ndarray] = []

    def _connect(self) -> None:
        self.i = 0

    def _read(self) -> StylusSample | None:
        if self.i >= len(self.samples):
            return None
        s = self.samples[self.i]
        self.i += 1
        return s

    def _send_feedback(self, force: np.ndarray) -> None:
        self.forces.append(force)

    def _disconnect(self) -> None:
        self.i = len(self.samples)


def sample(
    pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0), buttons: int = BUTTON_ENABLE
) -> StylusSample:
    return StylusSample(
        t=0.0, pos=np.asarray(pos, float), quat=np.asarray(quat, float), buttons=buttons
    )
