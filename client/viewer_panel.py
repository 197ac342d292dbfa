"""The viewer's GUI panel: who drives, Home / New attempt / Reset view, intention bars, accept,
teach."""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from telesdm.client.viewer_control import who_drives
from telesdm.protocol import ArmState

if TYPE_CHECKING:
    from telesdm.client.viewer import Viewer

__all__ = ["NEW_TASK", "REASON_WORDS", "Panel", "latency_text", "undecided_text"]

log = logging.getLogger(__name__)

NEW_TASK = "(new task)"

P_HELP = (
    "*p*: how likely each task is, from how well its memory predicts the motion so far. "
    "When one task is sure enough, the service offers to finish it."
)


REASON_WORDS = {
    "threshold": "no task is likely enough yet",
    "reach": "the motion is not yet near enough the leading task's end, nor nearer to it than to the others'",
    "consecutive keyframes": "the leading task has not led for long enough yet",
    "novelty gate": "the motion is less like the leading task than its demonstrations were",
    "unknown": "the motion is like none of the learnt tasks",
}
"""An estimate's ``reason`` (why it is not decided, ``docs/intention.md``) in words."""


def undecided_text(reason: str) -> str:
    """The panel's words for an estimate not decided for ``reason`` (``""``: none given).

    Example:
        >>> undecided_text("threshold")
        'not decided: no task is likely enough yet'
        >>> undecided_text("a reason of a newer service")
        'not decided: a reason of a newer service'
    """
    return f"not decided: {REASON_WORDS.get(reason, reason)}" if reason else "not decided"


def latency_text(p50_ms: float) -> str:
    """The panel's latency: ``—`` until a command's state has come back."""
    return "—" if not math.isfinite(p50_ms) else f"{p50_ms:.1f} ms"


class Panel:
    """Builds the GUI of a :class:`~telesdm.client.viewer.Viewer` and keeps it current."""

    def __init__(self, viewer: Viewer) -> None:
        self.viewer = viewer
        gui = viewer.server.gui
        scene = viewer.scene
        tasks = scene.task_names
        self.robot_folder = gui.add_folder("Robot")
        with self.robot_folder:
            self.status = gui.add_markdown("**connection** waiting for the robot server")
            self.take = gui.add_button("Take control", hint="make this tab the driver")
            self.home = gui.add_button(
                "Home", hint="bring the arm home along a clear way; a new attempt starts there"
            )
            self.again = gui.add_button(
                "New attempt", hint="the intention estimate starts again where the arm is"
            )
            self.reset = gui.add_button(
                "Reset view", hint="this tab's camera back on the work cell, where it started"
            )
            self.rotate = gui.add_checkbox(
                "Turn the tool", initial_value=False, hint="show the gizmo's rotation rings"
            )
            self.control_md = gui.add_markdown("")
        self.take.on_click(lambda ev: viewer.take_control(getattr(ev, "client_id", None)))

        def home(_: object) -> None:  # the reply shows in the control line
            viewer.control.home()

        def new_attempt(_: object) -> None:
            viewer.control.new_attempt()

        self.home.on_click(home)
        self.reset.on_click(lambda ev: viewer.reset_view(getattr(ev, "client", None)))
        self.again.on_click(new_attempt)
        self.rotate.on_update(lambda ev: viewer.set_rotation(bool(self.rotate.value)))
        self.home.disabled = not viewer.gizmo_drives
        self.rotate.disabled = not viewer.gizmo_drives
        # Each tab's own line (a per-client element): who drives and how to take over. The
        # status names the driver by id, which a tab cannot tell is its own.
        self.tab_md: dict[int, Any] = {}
        if viewer.gizmo_drives:
            viewer.server.on_client_connect(self._on_connect)
            viewer.server.on_client_disconnect(lambda c: self.tab_md.pop(c.client_id, None))
        with gui.add_folder("Intention"):
            self.intent_md = gui.add_markdown("**intention** no estimate yet")
            self.help_md = gui.add_markdown(P_HELP)
            self.bar_md: dict[str, Any] = {}
            self.bars: dict[str, Any] = {}
            for task in scene.tasks:
                self.bar_md[task.name] = gui.add_markdown(self._bar_text(task.name, 0.0))
                self.bars[task.name] = gui.add_progress_bar(0.0, color="blue")
            self.accept = gui.add_button("Accept assistance", disabled=True, color="green")
            self.assist_md = gui.add_markdown("**assistance** idle")
            self.novel_md = gui.add_markdown("")
            self.novel_name = gui.add_text("name the motion", initial_value="", visible=False)
            self.learn = gui.add_button("Learn as a new task", visible=False)
        self.accept.on_click(lambda ev: self._on_accept())
        self.learn.on_click(lambda ev: self._on_learn())
        self._novel = False
        with gui.add_folder("Teach"):
            self.label = gui.add_dropdown("label", (*tasks, NEW_TASK), initial_value=tasks[0])
            self.new_name = gui.add_text("new task", initial_value="")
            self.record = gui.add_button("Record", color="red")
            self.save = gui.add_button("Save demonstration", disabled=True)
            self.teach_md = gui.add_markdown("not recording")
        self.record.on_click(lambda ev: self._on_record())
        self.save.on_click(lambda ev: self._on_save())

    def _bar_text(self, name: str, p: float) -> str:
        """A task's line: its name, its probability and the scene's description of it."""
        try:
            description = self.viewer.scene.task(name).description
        except Exception:  # a task the memory learnt that the scene does not have
            description = "learnt in the viewer"
        return f"**{name}** p={p:.2f}  \n*{description}*"

    # -- callbacks ---------------------------------------------------------------------------
    def _on_connect(self, client: Any) -> None:
        with self.robot_folder:
            md = client.gui.add_markdown(
                self.tab_text(client.client_id), order=self.take.order - 0.5
            )
        self.tab_md[client.client_id] = md

    def tab_text(self, client_id: int) -> str:
        """The line the tab ``client_id`` shows about itself: who drives, how to take over."""
        v = self.viewer
        st = v.link.state()
        controller, mode = (st.controller, st.mode) if st is not None else ("", "idle")
        return who_drives(client_id, v.driver, controller, mode, v.client_id, v.control.homing)

    def _on_accept(self) -> None:
        rep = self.viewer.accept_assistance()
        if rep is None:
            self.assist_md.content = "**assistance** no intention service answered (lease kept)"
        else:
            kept = "" if rep.state == "running" else " (lease kept)"
            text = f"**assistance** {rep.state} {rep.task} {rep.detail}".strip()
            self.assist_md.content = text + kept

    def _on_learn(self) -> None:
        rep = self.viewer.control.learn(self.novel_name.value)
        if rep is not None and rep.state != "failed":
            self._novel = False
            self.novel_md.content = ""

    def _on_record(self) -> None:
        rec = self.viewer.recorder
        if rec.recording:
            n = rec.stop()
            self.record.label = "Record"
            self.save.disabled = n < 2
            self.teach_md.content = f"recorded {n} samples; label it and save"
        else:
            rec.start()
            self.record.label = "Stop"
            self.save.disabled = True
            self.teach_md.content = "recording..."

    def _on_save(self) -> None:
        label = self.label.value
        if label == NEW_TASK:
            label = self.new_name.value.strip()
            if not label:
                self.teach_md.content = "give the new task a name first"
                return
        try:
            path = self.viewer.recorder.save(label)
        except ValueError as exc:
            self.teach_md.content = str(exc)
            return
        self.save.disabled = True
        self.teach_md.content = f"saved as **{label}** ({path.parent})"
        log.info("demonstration %r saved to %s", label, path.parent)

    # -- refresh -----------------------------------------------------------------------------
    def update(self, st: ArmState | None) -> None:
        """Show the latest state, estimate and statuses."""
        v = self.viewer
        self._status(st)
        self.control_md.content = v.control.message
        est = v.estimate
        if est is not None:
            self._intention(est)
        if v.assist_status is not None:
            a = v.assist_status
            self.assist_md.content = f"**assistance** {a.state} {a.task} {a.detail}".strip()
        if v.recorder.recording:
            self.teach_md.content = f"recording... {v.recorder.n_samples} samples"
        for client_id, md in list(self.tab_md.items()):
            text = self.tab_text(client_id)
            if md.content == text:
                continue
            try:
                md.content = text
            except RuntimeError:  # the tab closed: viser removed its elements already
                self.tab_md.pop(client_id, None)

    def _status(self, st: ArmState | None) -> None:
        loop = self.viewer.loop
        if loop is not None and loop.error is not None:
            self.status.content = (
                f"**teleop stopped**: {type(loop.error).__name__}: {loop.error}  \n"
                "the lease is released; restart the client"
            )
        elif st is None:
            self.status.content = "**connection** no state from the robot server"
        else:
            v = self.viewer
            lease = "held" if (loop is not None and loop.link.holds_lease) else "not held"
            lat = latency_text(loop.stats.latency_p50_ms() if loop is not None else math.nan)
            driver = "none" if v.driver is None else f"tab {v.driver}"
            touched = f"{st.touched} ({st.side})" if st.touched else "-"
            force = float(np.linalg.norm(st.force))
            self.status.content = (
                f"**connection** up · **mode** {st.mode} · **controller** {st.controller or '-'}  \n"
                f"**lease** {lease} · **driver** {driver} · **latency** {lat}  \n"
                f"**touched** {touched} · **force** {force:.0f} N"
            )

    def _intention(self, est: Any) -> None:
        for i, name in enumerate(est.classes):
            p = float(est.proba[i]) if i < len(est.proba) else 0.0
            if name not in self.bars:
                continue  # a task learnt since the page was built: named in the line below
            self.bars[name].value = float(np.clip(100.0 * p, 0.0, 100.0))
            self.bar_md[name].content = self._bar_text(name, p)
        extra = [c for c in est.classes if c not in self.bars]
        label = est.label or "— (no task leads yet)"
        flag = " · **offer**" if est.offer else (" · unknown motion" if est.unknown else "")
        if not est.decided and est.reason:  # an older service gives no reason
            flag = f" · {undecided_text(est.reason)}"
        more = f"  \nalso learnt: {', '.join(extra)}" if extra else ""
        self.intent_md.content = (
            f"**intention** {label} · confidence {est.confidence:.2f} · "
            f"progress {est.progress:.0%}{flag}{more}"
        )
        self.accept.disabled = not est.offer
        if est.unknown and not self._novel:
            self._novel = True
            self.novel_md.content = (
                "This motion is like none of the learnt tasks. Name it to learn it as a new"
                " task: the next such motion is recognised."
            )
        elif self._novel and not est.unknown and est.label and est.confidence > 0.5:
            self._novel = False  # a new trajectory, recognised: the question is gone
            self.novel_md.content = ""
        self.novel_name.visible = self._novel
        self.learn.visible = self._novel
