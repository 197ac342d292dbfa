"""The viewer's actions beyond dragging: *Home*, *New attempt*, naming a motion, the idle lease.

:class:`ViewerControl` brings the arm home along a planned way (:func:`~.homing.go_home` with
the scene) and then starts a new trajectory for the intention service, asks for a new attempt
where the arm is (``reset``), has an unknown motion learnt as a task (``learn``), and gives the
lease up once the driving tab has not dragged for ``release_s``. :func:`who_drives` is the
per-tab line that says who drives and how to take over.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from telesdm.client.homing import at_home, go_home
from telesdm.protocol import AssistReply
from telesdm.protocol.intent_link import IntentClient

if TYPE_CHECKING:
    from telesdm.client.viewer import Viewer

__all__ = ["ViewerControl", "ViewerIntent", "who_drives"]

log = logging.getLogger(__name__)

CANCEL_WAIT_S = 3.0
"""How long *Home* waits for a cancelled completion to give the lease back, seconds."""


class ViewerIntent(IntentClient):
    """The viewer's client of the intention service: accept and cancel, plus the two requests
    of its *New attempt* and *Learn* buttons."""

    def reset(self, timeout_s: float = 2.0) -> AssistReply | None:
        """Start a new trajectory where the arm is (``AssistRequest`` action ``reset``)."""
        return self._request("reset", "", timeout_s)

    def learn(self, task: str, timeout_s: float = 2.0) -> AssistReply | None:
        """Learn the current trajectory as ``task`` (action ``learn``; a new name: a new SDM)."""
        return self._request("learn", task, timeout_s)


def who_drives(
    tab: int, driver: int | None, controller: str, mode: str, viewer_id: str, homing: bool
) -> str:
    """The line the tab ``tab`` shows about who drives the arm and how to take over.

    Args:
        tab: The tab's viser client id.
        driver: The viewer's driving tab, or ``None``.
        controller: The lease holder in the latest state (``""``: nobody).
        mode: The server's mode (``assist`` while the intention service completes a task).
        viewer_id: The viewer's own client id (its loop's lease).
        homing: *Home* is moving the arm.

    Example:
        >>> who_drives(2, 1, "viewer-1", "teleop", "viewer-1", False)
        '**this tab** (tab 2) watches · tab 1 drives: press *Take control* to drive'
    """
    me = f"**this tab** (tab {tab})"
    if homing:
        return f"{me}: *Home* is moving the arm"
    if controller and controller != viewer_id:
        if mode == "assist":
            how = "drag the gizmo" if driver == tab else "press *Take control*, then drag"
            return f"{me}: the assistance drives · {how} to take control back"
        return f"{me}: {controller} drives the arm · the lease frees when it stops"
    if driver == tab:
        if controller == viewer_id:
            return f"{me} drives"
        return f"{me} drives · the lease is free: drag the gizmo to move the arm"
    if driver is None:
        return f"{me} watches · no tab drives: drag the gizmo to drive"
    return f"{me} watches · tab {driver} drives: press *Take control* to drive"


class ViewerControl:
    """*Home*, *New attempt*, *Learn* and the idle lease of one :class:`~.viewer.Viewer`.

    Args:
        viewer: The viewer (its loop, link, stylus, gizmo, intention client and scene).
        release_s: Give the lease up this long after the driving tab's last drag, seconds
            (0: keep it).

    Attributes:
        homing: *Home* is moving the arm (the gizmo does not drive meanwhile).
        message: The outcome of the last action, for the panel.
    """

    def __init__(self, viewer: Viewer, release_s: float) -> None:
        self.viewer = viewer
        self.release_s = release_s
        self.homing = False
        self.message = ""
        self._thread: threading.Thread | None = None

    # -- the idle lease ----------------------------------------------------------------------
    def release_if_idle(self) -> bool:
        """Give the gizmo loop's lease up if no tab has dragged for ``release_s``; whether it
        did. Another client may then take the arm; the driving tab's next drag takes the lease
        again if it is free."""
        v, loop = self.viewer, self.viewer.loop
        if not v.gizmo_drives or loop is None or self.release_s <= 0 or self.homing:
            return False
        if not loop.link.holds_lease or v.stylus.idle_s < self.release_s:
            return False
        loop.yield_lease()
        log.info("no drag for %.0f s: lease released", self.release_s)
        return True

    # -- Home --------------------------------------------------------------------------------
    def home(self) -> bool:
        """Bring the arm home in a background thread; ``False`` if it is moving home already
        or the gizmo does not drive (another device's loop owns the arm)."""
        v = self.viewer
        if self.homing or not v.gizmo_drives or v.loop is None:
            return False
        self.homing = True
        self.message = "*Home*: moving the arm home"
        self._thread = threading.Thread(target=self._home, name="viewer-home", daemon=True)
        self._thread.start()
        return True

    def _home(self) -> None:
        v = self.viewer
        loop = v.loop
        assert loop is not None
        try:
            v.stylus.set_enabled(False)  # the gizmo sends nothing while the arm moves home
            if not self._take_lease():
                return
            q_home = np.asarray(v.info.q_home, float)
            st = go_home(loop, q_home, lockstep=False, scene=v.scene)
            if st is None:
                self.message = "*Home*: another client holds the lease"
                return
            v.stylus.place(np.asarray(st.tool_pos, float), np.asarray(st.tool_quat, float))
            if not at_home(st, q_home):
                far = float(np.max(np.abs(np.asarray(st.q) - q_home)))
                self.message = f"*Home*: stopped {far:.2f} rad short of home (blocked?)"
                return
            rep = v.intent.reset(timeout_s=2.0)  # a new trajectory starts here, for sure
            self.message = "*Home*: at home" + ("" if rep is not None else " (no service)")
        except Exception as exc:  # shown in the panel; the viewer keeps running
            log.exception("Home failed")
            self.message = f"*Home* failed: {type(exc).__name__}: {exc}"
        finally:
            self.homing = False

    def _take_lease(self) -> bool:
        """The gizmo loop's lease for *Home*: taken if free, after cancelling the assistance
        if it completes a task; refused if another operator drives."""
        v = self.viewer
        loop = v.loop
        assert loop is not None
        link = loop.link
        if link.holds_lease:
            return True
        st = link.state()
        cancelled = st is not None and bool(st.controller) and st.mode == "assist"
        if cancelled:
            v.intent.cancel(timeout_s=1.0)
        deadline = time.monotonic() + CANCEL_WAIT_S
        rep = link.acquire(loop.cfg.lease_ms, timeout_s=1.0)
        while not rep.granted and cancelled and time.monotonic() < deadline:
            time.sleep(0.1)  # the completion gives the lease back within a control period
            rep = link.acquire(loop.cfg.lease_ms, timeout_s=1.0)
        if not rep.granted:
            self.message = f"*Home*: the lease is held by {rep.holder or 'another client'}"
            return False
        loop.takeover.drove()
        return True

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for a *Home* under way."""
        if self._thread is not None:
            self._thread.join(timeout_s)

    # -- the intention service ---------------------------------------------------------------
    def new_attempt(self) -> AssistReply | None:
        """Ask the service to start the estimate again where the arm is (``reset``)."""
        rep = self.viewer.intent.reset(timeout_s=2.0)
        self.message = _said("*New attempt*", rep)
        return rep

    def learn(self, name: str) -> AssistReply | None:
        """Ask the service to learn the current motion as the task ``name`` (Sect. 7.6)."""
        name = name.strip()
        if not name:
            self.message = "give the motion a name first"
            return None
        rep = self.viewer.intent.learn(name, timeout_s=2.0)
        self.message = _said(f"*Learn* {name!r}", rep)
        return rep


def _said(what: str, rep: Any) -> str:
    if rep is None:
        return f"{what}: no intention service answered"
    return f"{what}: {rep.state} {rep.detail}".strip()
