"""The viewer's GUI panel: status, intention bars, accept button, record / label / teach."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from telesdm.protocol import ArmState

if TYPE_CHECKING:
    from telesdm.client.viewer import Viewer

__all__ = ["NEW_TASK", "Panel"]

log = logging.getLogger(__name__)

NEW_TASK = "(new task)"


class Panel:
    """Builds the GUI of a :class:`~telesdm.client.viewer.Viewer` and keeps it current."""

    def __init__(self, viewer: Viewer) -> None:
        self.viewer = viewer
        gui = viewer.server.gui
        tasks = viewer.scene.task_names
        self.robot_folder = gui.add_folder("Robot")
        with self.robot_folder:
            self.status = gui.add_markdown("**connection** waiting for the robot server")
            self.take = gui.add_button("Take control", hint="make this tab the driver")
        self.take.on_click(lambda ev: viewer.take_control(getattr(ev, "client_id", None)))
        # Each tab's own line (a per-client element): whether it drives or watches. The status
        # names the driver by id, which a tab cannot tell is its own.
        self.tab_md: dict[int, Any] = {}
        if viewer._gizmo_drives:
            viewer.server.on_client_connect(self._on_connect)
            viewer.server.on_client_disconnect(lambda c: self.tab_md.pop(c.client_id, None))
        with gui.add_folder("Intention"):
            self.intent_md = gui.add_markdown("**intention** no estimate yet")
            self.bar_md: dict[str, Any] = {}
            self.bars: dict[str, Any] = {}
            for name in tasks:
                self.bar_md[name] = gui.add_markdown(f"`{name}` p=0.00")
                self.bars[name] = gui.add_progress_bar(0.0, color="blue")
            self.accept = gui.add_button("Accept assistance", disabled=True, color="green")
            self.assist_md = gui.add_markdown("**assistance** idle")
        self.accept.on_click(lambda ev: self._on_accept())
        with gui.add_folder("Teach"):
            self.label = gui.add_dropdown("label", (*tasks, NEW_TASK), initial_value=tasks[0])
            self.new_name = gui.add_text("new task", initial_value="")
            self.record = gui.add_button("Record", color="red")
            self.save = gui.add_button("Save demonstration", disabled=True)
            self.teach_md = gui.add_markdown("not recording")
        self.record.on_click(lambda ev: self._on_record())
        self.save.on_click(lambda ev: self._on_save())

    # -- callbacks ---------------------------------------------------------------------------
    def _on_connect(self, client: Any) -> None:
        with self.robot_folder:
            md = client.gui.add_markdown(
                self.tab_text(client.client_id), order=self.take.order - 0.5
            )
        self.tab_md[client.client_id] = md

    def tab_text(self, client_id: int) -> str:
        """The line the tab ``client_id`` shows about itself."""
        driver = self.viewer.driver
        me = f"**this tab** (tab {client_id})"
        if driver == client_id:
            return f"{me} drives"
        if driver is None:
            return f"{me} watches · no tab drives: drag the gizmo to drive"
        return f"{me} watches · tab {driver} drives: press *Take control* to drive"

    def _on_accept(self) -> None:
        rep = self.viewer.accept_assistance()
        if rep is None:
            self.assist_md.content = "**assistance** no intention service answered (lease kept)"
        else:
            kept = "" if rep.state == "running" else " (lease kept)"
            text = f"**assistance** {rep.state} {rep.task} {rep.detail}".strip()
            self.assist_md.content = text + kept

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
        v = self.viewer
        loop = v.loop
        if loop is not None and loop.error is not None:
            self.status.content = (
                f"**teleop stopped**: {type(loop.error).__name__}: {loop.error}  \n"
                "the lease is released; restart the client"
            )
        elif st is None:
            self.status.content = "**connection** no state from the robot server"
        else:
            lease = "held" if (loop is not None and loop.link.holds_lease) else "not held"
            lat = loop.stats.latency_p50_ms() if loop is not None else float("nan")
            driver = "none" if v.driver is None else f"tab {v.driver}"
            touched = f"{st.touched} ({st.side})" if st.touched else "-"
            self.status.content = (
                f"**connection** up · **mode** {st.mode} · **controller** {st.controller or '-'}  \n"
                f"**lease** {lease} · **driver** {driver} · **latency** {lat:.2f} ms  \n"
                f"**touched** {touched}"
            )
        est = v.estimate
        if est is not None:
            for i, name in enumerate(est.classes):
                if name not in self.bars:
                    continue
                p = float(est.proba[i]) if i < len(est.proba) else 0.0
                b = float(est.belief[i]) if i < len(est.belief) else 0.0
                self.bars[name].value = float(np.clip(100.0 * p, 0.0, 100.0))
                self.bar_md[name].content = f"`{name}` p={p:.2f} belief={b:.2f}"
            flag = " · **offer**" if est.offer else (" · unknown" if est.unknown else "")
            self.intent_md.content = (
                f"**intention** {est.label} · confidence {est.confidence:.2f} · "
                f"progress {est.progress:.0%}{flag}"
            )
            self.accept.disabled = not est.offer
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
