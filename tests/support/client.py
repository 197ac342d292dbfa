"""Helpers shared by the client tests: an in-process robot server, a list-driven device and a
stand-in for the intention service's ``Keys.assist`` queryable."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar

import numpy as np

from telesdm.client.devices.base import BUTTON_ENABLE, DeviceConfig, StylusDevice, StylusSample
from telesdm.protocol import AssistReply, AssistRequest, Keys, decode, encode, now_ns
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.robot_link import RobotLink


@contextmanager
def robot(lockstep: bool = True, bus: BusConfig | None = None, **server_kw: Any) -> Iterator[Any]:
    """An in-process session with a running :class:`RobotServer` (stopped on exit)."""
    from telesdm.server.config import ServerConfig
    from telesdm.server.robot import RobotServer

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


class FakeAssist:
    """The assist side of the intention service, without the service: a queryable on
    ``Keys.assist`` and a lease holder (a second :class:`RobotLink`, role ``assist``).

    ``accept`` is answered with ``accept_state``; when that is ``running`` a thread takes the
    lease, retrying for ``lease_wait_s`` like the service (:attr:`granted` is set once it has
    it; never cleared). While it holds the lease it streams the arm's own pose as commands at
    50 Hz, as a completion does (so the server reports mode ``assist``). ``cancel`` releases
    the lease and is answered ``cancelled`` (unless ``obey_cancel`` is false). ``status`` is
    answered ``running`` with :attr:`accepted_by` while it holds the lease. Every accept and
    cancel is kept in :attr:`requests`, status queries in :attr:`status_requests`. A context
    manager.
    """

    def __init__(
        self,
        session: Any,
        robot: str = "pa10",
        accept_state: str = "running",
        lease_wait_s: float = 3.0,
        obey_cancel: bool = True,
        accepted_by: str = "",
    ) -> None:
        self.keys = Keys(robot)
        self.accepted_by = accepted_by  # who accepted the running completion (status replies)
        self.status_requests: list[AssistRequest] = []
        self.accept_state = accept_state
        self.obey_cancel = obey_cancel
        self.lease_wait_s = lease_wait_s
        self.requests: list[AssistRequest] = []
        self.granted = threading.Event()
        self.holder = RobotLink(session, robot=robot, client_id="fake-assist", role="assist")
        self._closed = threading.Event()
        self._threads: list[threading.Thread] = []
        self._queryable = session.declare_queryable(self.keys.assist, self._on_query)
        self._spawn(self._stream)

    @property
    def cancels(self) -> list[AssistRequest]:
        """The ``cancel`` requests received."""
        return [r for r in self.requests if r.action == "cancel"]

    def take_lease(self, timeout_s: float = 5.0) -> bool:
        """Take the lease now (as if a completion were running)."""
        ok = self.holder.acquire(timeout_s=timeout_s).granted
        if ok:
            self.granted.set()
        return ok

    def _stream(self) -> None:
        while not self._closed.wait(0.02):
            st = self.holder.state()
            if self.holder.holds_lease and st is not None:
                try:
                    self.holder.send(np.asarray(st.q_cmd, float))
                except Exception:  # the lease went between the check and the send
                    pass

    def _on_query(self, query: Any) -> None:
        req = decode(query.payload.to_bytes(), AssistRequest)
        if req.action == "status":  # changes nothing: not one of the kept requests
            self.status_requests.append(req)
            running = self.holder.holds_lease
            rep = AssistReply(
                robot=req.robot,
                seq=req.seq,
                stamp_ns=now_ns(),
                state="running" if running else "idle",
                client=self.accepted_by if running else "",
            )
            query.reply(self.keys.assist, encode(rep))
            return
        self.requests.append(req)
        if req.action == "accept":
            self.accepted_by = req.client
            state = self.accept_state
            if state == "running":
                self._spawn(self._acquire)
        elif self.obey_cancel:
            state = "cancelled"
            self._spawn(self._release)
        else:
            state = "running"  # a completion that does not stop (the lease stays held)
        rep = AssistReply(
            robot=req.robot, seq=req.seq, stamp_ns=now_ns(), state=state, task=req.task
        )
        query.reply(self.keys.assist, encode(rep))

    def _spawn(self, fn: Any) -> None:
        # Lease requests are queries: not from inside the queryable's callback.
        t = threading.Thread(target=fn, daemon=True)
        self._threads.append(t)
        t.start()

    def _acquire(self) -> None:
        deadline = time.monotonic() + self.lease_wait_s
        while time.monotonic() < deadline:
            if self.holder.acquire(timeout_s=0.5).granted:
                self.granted.set()
                return
            time.sleep(0.05)

    def _release(self) -> None:
        if self.holder.holds_lease:
            self.holder.release()

    def close(self) -> None:
        self._closed.set()
        self._queryable.undeclare()
        for t in self._threads:
            t.join(timeout=5.0)
        self.holder.close()

    def __enter__(self) -> FakeAssist:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def still_recording(n: int, **meta: Any) -> Any:
    """A stylus recording of ``n`` samples at 100 Hz that holds still with enable pressed."""
    from telesdm.protocol.stylus_file import StylusRecording

    return StylusRecording(
        t=np.arange(n) * 0.01,
        pos=np.zeros((n, 3)),
        quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        buttons=np.ones(n, int),
        meta=dict(meta),
    )
