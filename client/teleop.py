"""The teleop loop: stylus -> mapping (clutch) -> gradient-descent IK -> joint command -> server.

Every tick (default 100 Hz) :class:`TeleopLoop` reads the device, maps the stylus pose into the
tool frame (:class:`~telesdm.kinematics.StylusMapping`), solves the IK warm-started from the last
solution (:mod:`.ik_fallback`), sends the joint target through a
:class:`~telesdm.protocol.robot_link.RobotLink` and renders the force feedback (:mod:`.feedback`).
Commands flow only while the deadman is held and this loop holds the lease; without it the loop
watches and :mod:`.takeover` decides when to take it. ``docs/client.md`` has every rule.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from telesdm.client.devices.base import StylusDevice, StylusSample, quat_to_matrix
from telesdm.client.feedback import ForceFeedback
from telesdm.client.ik_fallback import FallbackIK
from telesdm.client.rate_loop import RateLoop
from telesdm.client.reconnect import RestartDetector
from telesdm.client.stats import LATE_PERIODS, CommandLatency, TeleopStats
from telesdm.client.takeover import Action, TakeoverPolicy
from telesdm.client.teleop_config import TeleopConfig
from telesdm.errors import TelesdmError
from telesdm.kinematics import GradientDescentIK, MappingConfig, RobotModel, StylusMapping
from telesdm.protocol import ArmState
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.robot_link import RobotLink

__all__ = ["OVERLOAD_LOG_S", "ServerNotFoundError", "TeleopConfig", "TeleopLoop", "TeleopStats"]

log = logging.getLogger(__name__)

OVERLOAD_LOG_S = 5.0
"""An overloaded loop (late ticks) says so at most this often, seconds."""


class ServerNotFoundError(TelesdmError, ConnectionError):
    """No robot server answered within the timeout.

    Attributes:
        robot: The robot id looked for.
        timeout_s: How long it was waited for, seconds.
    """

    def __init__(self, robot: str, timeout_s: float) -> None:
        super().__init__(f"no robot server for {robot!r} within {timeout_s:g} s")
        self.robot = robot
        self.timeout_s = timeout_s


class TeleopLoop:
    """Drive the arm from a stylus device.

    Args:
        link: The robot link (its lease is acquired by :meth:`start` / :meth:`begin`).
        device: A connected (or connectable) stylus device.
        model: The robot model (default :meth:`RobotModel.pa10`).
        config: Loop settings.
        mapping: A stylus mapping (default: ``StylusMapping(MappingConfig())``).
        ik: An IK solver with ``track`` (default: ``GradientDescentIK(model)``).
        mapping_factory: Builds more mappings like ``mapping`` (the scripted device needs one).
    """

    def __init__(
        self,
        link: RobotLink,
        device: StylusDevice,
        model: RobotModel | None = None,
        config: TeleopConfig | None = None,
        mapping: Any = None,
        ik: Any = None,
        mapping_factory: Callable[[], Any] | None = None,
    ) -> None:

        self.link = link
        self.device = device
        self.model = model if model is not None else RobotModel.pa10()
        self.cfg = config or TeleopConfig()
        self.mapping_factory = mapping_factory or (lambda: StylusMapping(MappingConfig()))
        self.mapping = mapping if mapping is not None else self.mapping_factory()
        self.ik = ik if ik is not None else GradientDescentIK(self.model)
        if hasattr(self.ik, "warm_up"):
            self.ik.warm_up()  # compile the IK now, not on the operator's first motion
        self.stats = TeleopStats()
        self.q_cmd: np.ndarray | None = None
        self.tool_cmd: np.ndarray | None = None
        self.last_state: ArmState | None = None
        self.last_sample: StylusSample | None = None
        self.device_stopped = False
        """The device delivered samples and then stopped (``read`` returned ``None``)."""
        self.takeover = TakeoverPolicy(
            link.client_id, takeover_m=self.cfg.takeover_m, retry_s=self.cfg.takeover_retry_s
        )
        """When this loop, without the lease, takes it (fed and executed by the loop)."""
        cfg = self.cfg
        self._ik = FallbackIK(self.ik, self.stats, cfg.track_orientation, cfg.accept_pos_err_m)
        self._force = ForceFeedback(cfg.force_gain_n_per_m, cfg.max_force_n)
        self._latency = CommandLatency(link.client_id, self.stats.latency_ms)
        self._restarts = RestartDetector(cfg.reconnect_gap_s)
        self._anchored = False
        self._invalid_logged = 0.0
        self._clock = RateLoop(self.tick, cfg.rate_hz, name="teleop", on_error=self._died)
        self._last_tick_s: float | None = None  # when the last tick began (monotonic, s)
        self._lease_of_state = ""  # the lease held when the last state was accepted
        self._overload_logged_s = time.monotonic()
        self._logged_late = self._logged_ticks = 0
        self._window_gap_ms = 0.0
        self._intent: IntentClient | None = None
        link.on_state(self._on_state)

    @property
    def config(self) -> TeleopConfig:
        """The loop's settings."""
        return self.cfg

    @property
    def error(self) -> BaseException | None:
        """Why the background thread died (``None`` while it runs or after a clean stop)."""
        return self._clock.error

    @property
    def running(self) -> bool:
        """Whether the background thread (:meth:`start`) is alive."""
        return self._clock.running

    @property
    def force(self) -> np.ndarray:
        """The force rendered last, world frame, shape (3,), N."""
        return self._force.force

    # -- lifecycle ---------------------------------------------------------------------------
    def use_device(self, device: StylusDevice) -> None:
        """Swap the device (the previous one is disconnected) and forget the anchor, so one
        loop and one link serve many runs (``telesdm record``)."""
        if device is not self.device:
            self.device.disconnect()
        self.device = device
        self.device.connect()
        self._anchored = False
        self.q_cmd = None
        self.tool_cmd = None
        self.last_sample = None
        self.device_stopped = False
        self._last_tick_s = None
        if self.last_state is not None:
            self._ik.restart(np.asarray(self.last_state.q, float))
            self.device.observe(
                np.asarray(self.last_state.tool_pos, float),
                quat_to_matrix(self.last_state.tool_quat),
            )

    def begin(self, timeout_s: float = 5.0) -> None:
        """Wait for the server and its first state, acquire the lease, connect the device.

        The device is connected last, so a real-time device's clock (a replay) starts when
        the loop can use it. Also makes :attr:`intent` now, so a first take-over does not
        wait for its import.

        Raises:
            ServerNotFoundError: No robot server within ``timeout_s``.
        """
        _ = self.intent
        self._last_tick_s = None  # the first tick after this is not late
        if not self.link.wait_for_server(timeout_s):
            raise ServerNotFoundError(self.link.robot, timeout_s)
        granted = False
        if self.cfg.acquire_on_start:
            rep = self.link.acquire(self.cfg.lease_ms, timeout_s=timeout_s)
            granted = rep.granted
            if not granted:
                log.warning("lease not granted (%s, holder %r): watching", rep.reason, rep.holder)
        st = self.link.state() or self.link.wait_state(timeout_s=timeout_s)
        if st is None and granted and self.q_cmd is None:
            # A lockstep server publishes only in answer to commands: nudge it with its pose.
            st = self.link.step(self.link.info(timeout_s).q_home, timeout_s=timeout_s)
        if st is None:
            raise TelesdmError("no state from the robot server")
        self.device.connect()
        self._accept_state(st)

    def start(self, timeout_s: float = 5.0) -> TeleopLoop:
        """:meth:`begin`, then run the loop at ``rate_hz`` in a background thread."""
        self.begin(timeout_s)
        self._clock.start()
        return self

    def stop(self) -> None:
        """Stop the thread (if any), release the lease, disconnect the device, and close the
        intention-service client (a later :meth:`begin` makes a new one when needed)."""
        self._clock.stop()
        if self.link.holds_lease:
            try:
                self.link.release()
            except Exception:
                log.exception("lease release failed")
        if self._intent is not None:
            self._intent.close()
            self._intent = None
        self.device.disconnect()

    @property
    def intent(self) -> IntentClient:
        """This loop's client of the intention service (its id is the link's), made by
        :meth:`begin` (or here, on first use) and closed by :meth:`stop`. The loop cancels
        the assistance through it when the operator takes control back."""
        if self._intent is None:
            self._intent = IntentClient(self.link.session, self.link.robot, self.link.client_id)
        return self._intent

    def yield_lease(self) -> None:
        """Give the lease away (e.g. to the intention service's completion). The loop then
        watches; the device's take-over gesture takes control back (:mod:`.takeover`)."""
        if self.link.holds_lease:
            self.link.release()
        self.takeover.drove()  # the assistance takes over from us
        self._anchored = False
        self._force.zero(self.device)

    def acts_for(self, client_id: str) -> None:
        """Count ``client_id``'s accepts as this operator's (a viewer that accepts offers for
        the loop it shows)."""
        self.takeover.acts_for(client_id)

    def run(self, duration_s: float | None = None, until: Callable[[], bool] | None = None) -> None:
        """Run in this thread at ``rate_hz`` until ``duration_s`` passed or ``until()``."""
        self._clock.run(duration_s, until)

    def _died(self, exc: BaseException) -> None:
        """The background thread died of ``exc``: nobody commands any more."""
        self.stats.connected = False
        try:
            if self.link.holds_lease:
                self.link.release()  # let another client drive
        except Exception:
            log.exception("lease release failed")
        try:
            self._force.zero(self.device, force=True)
        except Exception:
            log.exception("zeroing the force failed")

    # -- states ------------------------------------------------------------------------------
    def _on_state(self, st: ArmState) -> None:
        """Every state, on the link's state thread: outages and latencies."""
        self._restarts.arrived(st.seq, time.monotonic())
        self._latency.on_state(st.controller, st.cmd_seq, time.perf_counter())

    def _accept_state(self, st: ArmState) -> None:
        if self._restarts.accept(st.seq, time.monotonic()):
            if self._still_ours(st):
                self.stats.count("state_gaps")  # a starved client: the same server, our lease
                log.info("no state for a while (state seq %d), still the lease held", st.seq)
            else:
                log.info("robot server back (state seq %d): re-anchoring", st.seq)
                self.stats.count("reconnects")
                self._anchored = False
                self.q_cmd = None
        if self._ik.q_warm is None or not self._anchored:
            self._ik.restart(np.asarray(st.q, float))
        self.takeover.observe(st.controller, st.mode)
        self.last_state = st
        self._lease_of_state = self.link.token
        self.stats.connected = True
        self.device.observe(np.asarray(st.tool_pos, float), quat_to_matrix(st.tool_quat))

    def _still_ours(self, st: ArmState) -> bool:
        """Whether a state after a silence comes from the server of the last state: its counter
        went on, and it names this client the controller under the lease held then (a new
        server knows no lease until this link takes one, with a new id). A loaded machine's
        silence is no restart: re-anchoring there would shift the mapping by the arm's lag."""
        last = self.last_state
        token = self.link.token
        return (
            last is not None
            and st.seq > last.seq
            and bool(token)
            and token == self._lease_of_state
            and st.controller == self.link.client_id
        )

    # -- one tick ----------------------------------------------------------------------------
    def tick(self, lockstep: bool = False) -> ArmState | None:
        """One control period: read, map, solve, send. Returns the state (lockstep) or None.

        Against the clock (not ``lockstep``) it also measures overload: a tick that begins
        late or whose work outlasts its period is counted (:class:`TeleopStats`), and a
        warning says so at most every :data:`OVERLOAD_LOG_S`; the loop goes on.

        Args:
            lockstep: Wait for the state reflecting the command (a lockstep server).
        """
        if lockstep:
            return self._tick(lockstep)
        t0 = time.monotonic()
        self._clock_tick(t0)
        try:
            return self._tick(lockstep)
        finally:
            if time.monotonic() - t0 > 1.0 / self.cfg.rate_hz:
                self.stats.count("overruns")

    def _clock_tick(self, now_s: float) -> None:
        """Count a tick that began late, and say so now and then."""
        stats, period_s = self.stats, 1.0 / self.cfg.rate_hz
        if self._last_tick_s is not None:
            gap_ms = (now_s - self._last_tick_s) * 1e3
            stats.tick_gap_ms.append(gap_ms)
            stats.max_tick_gap_ms = max(stats.max_tick_gap_ms, gap_ms)
            self._window_gap_ms = max(self._window_gap_ms, gap_ms)
            if gap_ms > LATE_PERIODS * period_s * 1e3:
                stats.count("late_ticks")
        self._last_tick_s = now_s
        if now_s - self._overload_logged_s >= OVERLOAD_LOG_S:
            late = stats.counters.get("late_ticks", 0)
            ticks = stats.counters.get("ticks", 0)
            if late > self._logged_late:
                log.warning(
                    "teleop loop overloaded: %d of %d ticks late (more than %.0f ms apart) in "
                    "the last %.0f s, longest gap %.0f ms; it goes on",
                    late - self._logged_late,
                    ticks - self._logged_ticks,
                    LATE_PERIODS * period_s * 1e3,
                    now_s - self._overload_logged_s,
                    self._window_gap_ms,
                )
            self._overload_logged_s, self._logged_late, self._logged_ticks = now_s, late, ticks
            self._window_gap_ms = 0.0

    def _tick(self, lockstep: bool) -> ArmState | None:
        self.stats.count("ticks")
        st = self.link.state()
        if st is not None and self._restarts.is_new(st.seq):
            self._accept_state(st)
        elif self._restarts.silent(time.monotonic()):
            self.stats.connected = False
        sample = self.device.read()
        if sample is None:
            self.stats.count("no_sample")
            self.device_stopped = self.last_sample is not None
            self._force.zero(self.device)
            return None
        self.device_stopped = False
        reason = sample.invalid_reason()
        if reason:
            self._ignore(reason)
            self._force.zero(self.device)
            return None
        self.last_sample = sample
        if not self._lease_ok(sample):
            self._force.zero(self.device)
            return None
        if not sample.enabled:
            self.stats.count("deadman")
            self._anchored = False
            self._force.zero(self.device)
            return None
        if not self._anchored:
            self._anchor(sample)
        tool_pos, tool_rot = self.mapping.map(sample.pos, sample.rot, sample.engaged)
        q = None
        if not sample.engaged:
            self.stats.count("clutched")  # the stylus moves freely while clutched
        else:
            q = self._ik.solve(np.asarray(tool_pos, float), np.asarray(tool_rot, float))
        if q is None:
            self._force.zero(self.device)
            return self._send(self.q_cmd, lockstep) if self.q_cmd is not None else None
        self.q_cmd = q
        self.tool_cmd = np.asarray(tool_pos, float)
        out = self._send(q, lockstep)
        tool = None if self.last_state is None else self.last_state.tool_pos
        self._force.render(self.device, self.tool_cmd, tool, self.mapping)
        return out

    def _ignore(self, reason: str) -> None:
        self.stats.count("invalid_sample")
        self.stats.last_invalid = reason
        now = time.monotonic()
        if now - self._invalid_logged > 1.0:
            self._invalid_logged = now
            log.warning("stylus sample ignored: %s", reason)

    def _anchor(self, sample: StylusSample) -> None:
        st = self.last_state
        assert st is not None, "begin() first"
        q = self.q_cmd if self.q_cmd is not None else np.asarray(st.q, float)
        pos, rot = self.model.fk(q)
        self.mapping.reset(pos, rot, sample.pos, sample.rot)
        self._ik.restart(q)
        self._anchored = True

    def _send(self, q: np.ndarray, lockstep: bool) -> ArmState | None:
        if not self.link.holds_lease:
            self.stats.count("no_lease")
            return None
        t0 = time.perf_counter()
        if lockstep:
            st = self.link.step(q, timeout_s=self.cfg.step_timeout_s)
            self.stats.latency_ms.append((time.perf_counter() - t0) * 1e3)
            self.stats.count("sent")
            self._accept_state(st)
            return st
        self._latency.sent(self.link.send(q), t0)
        self.stats.count("sent")
        return None

    # -- the take-over adapter: the policy decides, the loop acts ---------------------------
    def _lease_ok(self, sample: StylusSample) -> bool:
        """Whether we hold the lease; without it, feed :attr:`takeover` and do what it says."""
        if self.link.holds_lease:
            self.takeover.drove()
            return True
        self.stats.count("no_lease")
        self._anchored = False  # when this loop drives again, it starts from the arm's pose
        controller = None if self.last_state is None else self.last_state.controller
        gesture = self.device.takeover_gesture
        decision = self.takeover.decide(sample, controller, time.monotonic(), gesture)
        if decision.action is Action.ASK_OWNER:
            self.takeover.answer_owner(decision.holder, self._accepted_by())
            decision = self.takeover.decide(sample, controller, time.monotonic(), gesture)
        if decision.action is Action.CANCEL_AND_ACQUIRE:
            self.stats.count("takeover_tries")
            try:
                self.intent.cancel(timeout_s=0.5)
            except Exception:
                log.exception("assist cancel failed")
        if decision.action in (Action.ACQUIRE, Action.CANCEL_AND_ACQUIRE):
            if self.link.acquire(self.cfg.lease_ms, timeout_s=0.5).granted:
                if self.takeover.granted():
                    log.info("took control back from the assistance")
                    self.stats.count("takeovers")
                self.q_cmd = None
        return False

    def _accepted_by(self) -> str | None:
        """The client that accepted the running assistance, asking the service (``None``: no
        answer, or none runs)."""
        try:
            rep = self.intent.query_status(timeout_s=0.5)
        except Exception:
            log.exception("assist status query failed")
            return None
        return rep.client if rep is not None and rep.state == "running" else None
