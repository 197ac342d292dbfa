"""One accepted completion, from the lease to the report (thesis Sect. 5.2, Fig. 7.6).

Once an ``accept`` has claimed the :class:`CompletionRunner` (:mod:`telesdm.intent.live`), its
thread takes the control lease, plans the memory's remainder of the task
(:func:`~telesdm.intent.assist.path.plan_path`), streams it one target per control period,
hands the lease back and reports ``done``, ``cancelled`` or ``failed``. Whatever fails, the
lease is given back and ``failed`` is reported with the error.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from telesdm.intent.arm import ARM_BLOCKS
from telesdm.intent.assist.path import plan_path
from telesdm.intent.assist.plan import AssistRun, CompletionPlan
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.protocol import ArmState
from telesdm.protocol.scene import Scene

__all__ = ["CompletionRunner"]

log = logging.getLogger(__name__)

JOINTS = list(ARM_BLOCKS["joints"])  # the joints lead every layout's columns

SETTLE_S = 0.5
"""How long the last target is held after the path (the tool settles on the object), s."""


class CompletionRunner:
    """Runs one completion at a time for the intention service.

    Once the live state machine has claimed it (:meth:`claim`) for an accepted offer,
    :meth:`start` runs, in its own thread,

    1. **lease** — acquire the control lease (``role="assist"``, ``lease_ms``), retrying for up
       to ``lease_wait_s`` while the operator's client gives it up;
    2. **plan** — the memory's completion of the task from the trajectory observed so far
       (:meth:`~telesdm.intent.classifier.MultiSDMClassifier.complete`, joint columns), clipped to
       the joint limits, made into a velocity- and acceleration-limited path
       (:func:`~telesdm.intent.assist.path.plan_path`);
    3. **stream** — one target per control period (:class:`~telesdm.intent.assist.plan.AssistRun`),
       until the end, a :meth:`CompletionRunner.cancel`, the lease lost or the service stopping;
    4. **hand back** — release the lease;
    5. **report** — ``done`` (``success``: the task's object was touched from its required side),
       ``cancelled`` or ``failed`` with the reason, through the service's ``report`` callback.

    Args:
        cfg: The service's settings (``lease_ms``, ``lease_wait_s``, ``speed_scale``,
            ``accel_rad_s2``).
        link: The service's :class:`~telesdm.protocol.robot_link.RobotLink` (``role="assist"``).
        trajectory: Returns the features observed so far, shape (n_steps, n_features).
        report: Publishes a change of state: ``report(state, task, success, detail)``.
        on_end: Called as ``on_end(task, result, success)`` when a run that streamed ends
            (``result`` is ``done``, ``cancelled`` or ``failed``), after the lease is back and
            before the report (the service learns a confirmed trajectory there).
        stop: Set when the service stops.

    Attributes:
        scene: The task scene (for the touch check); fetched from the server when ``None``.
        task: The task of the current (or last) run.
        last_plan: The latest run's keyframes and path, or ``None``.
    """

    def __init__(
        self,
        cfg: IntentConfig,
        link: Any,
        trajectory: Callable[[], np.ndarray],
        report: Callable[[str, str, bool, str], Any],
        on_end: Callable[[str, str, bool], None],
        stop: threading.Event,
    ) -> None:
        self.cfg = cfg
        self.link = link
        self._trajectory = trajectory
        self._report = report
        self._on_end = on_end
        self._stop = stop
        self.scene: Any = None
        self.task = ""
        self.last_plan: CompletionPlan | None = None
        self._lock = threading.Lock()
        self._busy = False
        self._cancel = ""
        self._touched_ok = False
        self._run: AssistRun | None = None
        self._thread: threading.Thread | None = None

    @property
    def busy(self) -> bool:
        """Whether a completion is claimed or running."""
        return self._busy

    def claim(self, task: str) -> bool:
        """Claim the runner for ``task``; ``False`` if a completion is already running."""
        with self._lock:
            if self._busy:
                return False
            self._busy = True
            self.task = task
            self._cancel = ""
            self._touched_ok = False
            return True

    def start(self, clf: MultiSDMClassifier) -> None:
        """Run the claimed completion in a thread, with the memory ``clf``."""
        if not self._busy:
            raise RuntimeError("CompletionRunner.start without a claim")
        self._thread = threading.Thread(
            target=self._run_safely, args=(self.task, clf), name="intent-assist", daemon=True
        )
        self._thread.start()

    def cancel(self, reason: str) -> bool:
        """Ask the running completion to stop (it reports ``cancelled`` once the lease is
        back); ``False`` if none runs."""
        with self._lock:
            if not self._busy:
                return False
            self._cancel = reason
            return True

    def observe(self, st: ArmState) -> bool:
        """Check one state for the task's touch; whether it has been touched right so far."""
        scene = self.scene
        if scene is not None and st.touched and self.task in scene.task_names:
            if scene.task_done(self.task, st.touched, st.side):
                self._touched_ok = True
        return self._touched_ok

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for the current run to end."""
        run, thread = self._run, self._thread
        if run is not None:
            run.join(timeout_s)
        if thread is not None:
            thread.join(timeout_s)

    # ------------------------------------------------------------------------------ the run

    def _run_safely(self, task: str, clf: MultiSDMClassifier) -> None:
        try:
            self._run_once(task, clf)
        except Exception as exc:
            if self._stop.is_set():
                log.info("completion of %s ended by the shutdown (%s)", task, exc)
                return
            log.exception("completing %s failed", task)
            self._hand_back()
            self._busy = False
            self._report("failed", task, False, f"{type(exc).__name__}: {exc}")

    def _run_once(self, task: str, clf: MultiSDMClassifier) -> None:
        if not self._take_lease():
            return
        info = self.link.info(timeout_s=2.0)
        if self.scene is None and info.scene:
            self.scene = Scene.from_dict(info.scene)  # the server came up after the service
        prefix = self._trajectory()
        keyframes = clf.complete(prefix, task)[:, JOINTS]
        if not np.isfinite(keyframes).all():
            raise ValueError(f"the memory's completion of {task} is not finite")
        keyframes = np.clip(keyframes, np.asarray(info.q_min), np.asarray(info.q_max))
        dt = 1.0 / max(info.state_rate_hz, 1.0)
        q_start = prefix[-1, JOINTS]
        v_max = np.asarray(info.v_max) * self.cfg.speed_scale
        path = plan_path(q_start, keyframes, v_max, dt, self.cfg.accel_rad_s2)
        self.last_plan = CompletionPlan(task, q_start, keyframes, path, dt)
        log.info(
            "completing %s from %d states: %d keyframes, %d targets (%.1f s)",
            task,
            len(prefix),
            len(keyframes),
            len(path),
            len(path) * dt,
        )
        run = AssistRun(
            self._send_and_wait, path, int(SETTLE_S / dt), self.observe, self._why_stop, dt
        )
        self._run = run
        run.start()
        run.join()
        self._hand_back()
        success = run.result == "done" and self._touched_ok
        result = run.result if run.result in ("done", "cancelled", "failed") else "failed"
        try:
            self._on_end(task, result, success)  # before ``busy`` drops: no offer in between
        finally:
            self._busy = False
        if run.result == "done":
            self._report("done", task, success, "" if success else "not touched")
        elif run.result in ("cancelled", "failed"):
            self._report(run.result, task, False, run.detail)
        else:
            self._report("failed", task, False, f"ended as {run.result!r}: {run.detail}")

    def _take_lease(self) -> bool:
        """Acquire the lease, waiting for the operator's client to give it up."""
        deadline = time.monotonic() + self.cfg.lease_wait_s
        rep = self.link.acquire(duration_ms=self.cfg.lease_ms)
        while not rep.granted and time.monotonic() < deadline and not self._stop.is_set():
            time.sleep(0.05)
            rep = self.link.acquire(duration_ms=self.cfg.lease_ms)
        if not rep.granted:
            self._busy = False
            self._report("failed", self.task, False, f"lease refused: {rep.reason} {rep.holder}")
        return bool(rep.granted)

    def _hand_back(self) -> None:
        try:
            self.link.release()
        except Exception:
            log.exception("lease release failed")

    def _send_and_wait(self, q: np.ndarray) -> ArmState | None:
        # Pace by the server's states (one per control period, in lockstep one per command).
        # Not by ``cmd_seq``: that counts the commands of whichever client sent the last one.
        last = self.link.state()
        self.link.send(q)
        return self.link.wait_state(after_seq=None if last is None else last.seq, timeout_s=0.5)

    def _why_stop(self) -> str | None:
        if self._stop.is_set():
            return "service stopping"
        if self._cancel:
            return self._cancel
        if not self.link.holds_lease:
            return "lease lost"
        return None
