"""The teleop loop: stylus -> mapping (clutch) -> gradient-descent IK -> joint command -> server.

Every control tick (default 100 Hz) :class:`TeleopLoop` reads the device, maps the stylus pose
into the robot's tool frame (:class:`~telesdm.kinematics.StylusMapping`, with the clutch),
solves the gradient-descent IK warm-started from the last solution
(:meth:`~telesdm.kinematics.GradientDescentIK.track`), sends the joint target through a
:class:`~telesdm.protocol.robot_link.RobotLink`, and renders the force feedback of the thesis'
position-position architecture (commanded minus actual tool position) on the stylus.

Safety and bad input, by rule:

- **Force feedback only while the arm follows**: the force is rendered while the stylus is
  engaged and the IK solved; on every other path (deadman up, clutched, no lease, IK rejected,
  no or an invalid sample, the loop stopped or died) the device is sent zero force.
- **Deadman**: commands flow only while the enable button is held; let go and the loop stops
  sending, so the server's watchdog holds the arm. Press again and the mapping re-anchors at
  the arm's current tool pose (no jump).
- **Clutch**: while the clutch button is held the last command is repeated (the arm stays, the
  lease stays), the stylus moves freely; re-engaging re-anchors the mapping.
- **Device stops** (``read`` returns ``None``): nothing is sent; the watchdog holds the arm.
- **NaN / inf / malformed sample**: ignored, the reason logged (rate-limited) and counted.
- **IK without convergence**: if the full pose cannot be reached the tool position alone is
  tracked (counted ``ik_position_only``); if that fails too, beyond ``accept_pos_err_m``, the
  last good command stays (``ik_rejected``).
- **Lease**: acquired at start (``acquire_on_start``) and renewed by the link; a free lease
  (no controller) is acquired when the stylus moves by more than ``takeover_m`` with enable
  held. If another controller holds it, the loop watches. It takes control back (``cancel`` to the intention service, then ``acquire``,
  retried every ``takeover_retry_s``) only when the lease holder is the *assistance* (a
  controller seen in mode ``assist``), only if this loop's operator is the one the assistance
  took over from (this loop yielded or held the lease, or it has seen no other operator drive),
  and only on a deliberate act measured from when the assistance started: the stylus moved by
  more than ``takeover_m`` with enable held (:attr:`StylusDevice.takeover_gesture`
  ``"motion"``), or, for a hand-held haptic stylus (``"press"``), a fresh press of the enable
  button. A watching second operator never cancels another operator's assistance.
- **Loop thread dies** (an exception from the device, the IK, ...): the error is kept in
  :attr:`TeleopLoop.error`, the lease is released and the force zeroed.
- **Server restart**: a gap in the state stream with states missed (or a state counter going
  backwards) marks the link disconnected; when states resume the loop re-anchors at the new arm pose and the link
  re-acquires the lease (:class:`~telesdm.protocol.robot_link.RobotLink` does that in the background).

Latency (command sent -> first state of this client's commands that reflects it: ``controller``
is this link's client id and ``cmd_seq`` the command's) is measured on every command:
:attr:`TeleopLoop.stats`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from telesdm.client.devices.base import StylusDevice, StylusSample, quat_to_matrix
from telesdm.errors import ConfigError, TelesdmError
from telesdm.kinematics import (
    GradientDescentIK,
    MappingConfig,
    RobotModel,
    StylusMapping,
    force_feedback,
)
from telesdm.protocol import ArmState
from telesdm.protocol.intent_link import IntentClient

if TYPE_CHECKING:
    from telesdm.kinematics import RobotModel
    from telesdm.protocol.intent_link import IntentClient
    from telesdm.protocol.robot_link import RobotLink

__all__ = ["ServerNotFoundError", "TeleopConfig", "TeleopLoop", "TeleopStats"]

log = logging.getLogger(__name__)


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


@dataclass(frozen=True, kw_only=True)
class TeleopConfig:
    """Settings of the teleop loop."""

    rate_hz: float = field(default=100.0, metadata={"help": "control rate"})
    lease_ms: int = field(default=2000, metadata={"help": "control lease length (renewed)"})
    track_orientation: bool = field(
        default=True, metadata={"help": "IK on the full tool pose (else position only)"}
    )
    accept_pos_err_m: float = field(
        default=0.01, metadata={"help": "IK results worse than this keep the last command"}
    )
    force_gain_n_per_m: float = field(default=200.0, metadata={"help": "force feedback gain"})
    max_force_n: float = field(default=7.9, metadata={"help": "force feedback limit"})
    takeover_m: float = field(
        default=0.01, metadata={"help": "stylus motion that takes control back from assistance"}
    )
    takeover_retry_s: float = field(
        default=0.25, metadata={"help": "time between two attempts to take control back"}
    )
    reconnect_gap_s: float = field(
        default=0.5, metadata={"help": "no state this long: the server is gone"}
    )
    step_timeout_s: float = field(
        default=5.0, metadata={"help": "lockstep: wait this long for a command's state"}
    )
    acquire_on_start: bool = field(
        default=True,
        metadata={"help": "take the lease at start (else when the stylus first moves)"},
    )

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError("rate_hz", self.rate_hz, "must be > 0")
        for name in (
            "accept_pos_err_m",
            "lease_ms",
            "takeover_m",
            "takeover_retry_s",
            "reconnect_gap_s",
            "step_timeout_s",
        ):
            value = getattr(self, name)
            if not value > 0:  # also refuses NaN
                raise ConfigError(name, value, "must be > 0")
        for name in ("force_gain_n_per_m", "max_force_n"):
            value = getattr(self, name)
            if not value >= 0:
                raise ConfigError(name, value, "must be >= 0")


@dataclass
class TeleopStats:
    """What the loop did, for the viewer, the health message and the tests.

    Attributes:
        counters: ``ticks``, ``sent``, ``no_sample``, ``invalid_sample``, ``deadman``,
            ``clutched``, ``ik_position_only`` (full pose out of reach: position tracked),
            ``ik_rejected``, ``no_lease``, ``reconnects``, ``takeover_tries`` (cancel +
            acquire sent), ``takeovers`` (lease taken back).
        latency_ms: Recent command -> state latencies, milliseconds.
        ik_ms: Recent IK solve times, milliseconds.
        last_invalid: Reason the last invalid sample was ignored.
        connected: States are arriving.
    """

    counters: dict[str, int] = field(default_factory=dict)
    latency_ms: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    ik_ms: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    last_invalid: str = ""
    connected: bool = False

    def count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def latency_p50_ms(self) -> float:
        """Median of the recent latencies (NaN before the first)."""
        return float(np.median(self.latency_ms)) if self.latency_ms else float("nan")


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
        self.force = np.zeros(3)
        self.last_state: ArmState | None = None
        self.last_sample: StylusSample | None = None
        self.device_stopped = False
        """The device delivered samples and then stopped (``read`` returned ``None``)."""
        self.error: BaseException | None = None
        """Why the background thread died (``None`` while it runs or after a clean stop)."""
        self._q_ik: np.ndarray | None = None
        self._anchored = False
        self._watch: _Watch | None = None
        # Mode (``teleop`` / ``assist``) each lease holder was last seen driving in, and the
        # last operator (``teleop`` controller) seen: who an assistance took over from.
        self._roles: dict[str, str] = {}
        self._last_operator: str | None = None
        self._owner_check: tuple[str, bool] | None = None  # (assistance holder, accepted by us)
        self._principals = {link.client_id}  # clients whose accepts are this operator's
        # (seq, perf_counter at send) of the commands in flight, oldest first: appended on the
        # loop thread, consumed on the link's state thread.
        self._sent: deque[tuple[int, float]] = deque(maxlen=200)
        self._sent_lock = threading.Lock()
        self._last_state_t = 0.0
        self._last_rx = 0.0
        self._last_rx_seq = 0
        self._server_gap = False
        self._last_state_seq = -1
        self._invalid_logged = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._intent: IntentClient | None = None
        link.on_state(self._on_state)

    @property
    def config(self) -> TeleopConfig:
        """The loop's settings."""
        return self.cfg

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
        if self.last_state is not None:
            self._q_ik = np.asarray(self.last_state.q, float).copy()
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
        self.error = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="teleop", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread (if any), release the lease, disconnect the device, and close the
        intention-service client (a later :meth:`begin` makes a new one when needed)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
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
            # Imported here: telesdm.memory is heavy and not needed to import the loop.

            self._intent = IntentClient(self.link.session, self.link.robot, self.link.client_id)
        return self._intent

    def yield_lease(self) -> None:
        """Give the lease away (e.g. to the intention service's completion). The loop then
        watches; the take-over gesture (see the module doc) takes control back."""
        if self.link.holds_lease:
            self.link.release()
        self._last_operator = self.link.client_id  # the assistance takes over from us
        self._watch = None
        self._anchored = False
        self._zero_feedback()

    def run(self, duration_s: float | None = None, until: Callable[[], bool] | None = None) -> None:
        """Run in this thread at ``rate_hz`` until ``duration_s`` passed or ``until()``."""
        period = 1.0 / self.cfg.rate_hz
        t_end = None if duration_s is None else time.monotonic() + duration_s
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.tick()
            if until is not None and until():
                return
            if t_end is not None and time.monotonic() >= t_end:
                return
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()

    def _run(self) -> None:
        try:
            self.run()
        except Exception as exc:
            log.exception("teleop loop died")
            self.error = exc
            self.stats.connected = False
            try:
                if self.link.holds_lease:
                    self.link.release()  # nobody commands any more: let another client drive
            except Exception:
                log.exception("lease release failed")
            try:
                self._zero_feedback(force=True)
            except Exception:
                log.exception("zeroing the force failed")

    @property
    def running(self) -> bool:
        """Whether the background thread (:meth:`start`) is alive."""
        return self._thread is not None and self._thread.is_alive()

    # -- states ------------------------------------------------------------------------------
    def _on_state(self, st: ArmState) -> None:
        now = time.monotonic()
        # A gap is an outage only if states were missed: a stalled client, or a lockstep server
        # that waits for commands, has a pause in arrival but no hole in the state counter.
        missed = st.seq > self._last_rx_seq + 1
        if self._last_rx and now - self._last_rx > self.cfg.reconnect_gap_s and missed:
            self._server_gap = True
        self._last_rx, self._last_rx_seq = now, st.seq
        if st.controller != self.link.client_id:
            return  # cmd_seq counts another client's commands
        t_sent = None
        with self._sent_lock:
            while self._sent and self._sent[0][0] <= st.cmd_seq:
                seq, t = self._sent.popleft()
                if seq == st.cmd_seq:
                    t_sent = t
        if t_sent is not None:
            self.stats.latency_ms.append((time.perf_counter() - t_sent) * 1e3)

    def _accept_state(self, st: ArmState) -> None:
        now = time.monotonic()
        restarted = st.seq < self._last_state_seq or self._server_gap
        self._server_gap = False
        if self.last_state is not None and restarted and st.seq != self._last_state_seq:
            log.info("robot server back (state seq %d): re-anchoring", st.seq)
            self.stats.count("reconnects")
            self._anchored = False
            self.q_cmd = None
        if self._q_ik is None or not self._anchored:
            self._q_ik = np.asarray(st.q, float).copy()
        if st.controller and st.mode in ("teleop", "assist"):
            self._roles[st.controller] = st.mode
            if st.mode == "teleop":
                self._last_operator = st.controller
        self.last_state, self._last_state_t, self._last_state_seq = st, now, st.seq
        self.stats.connected = True
        self.device.observe(np.asarray(st.tool_pos, float), quat_to_matrix(st.tool_quat))

    # -- one tick ----------------------------------------------------------------------------
    def tick(self, lockstep: bool = False) -> ArmState | None:
        """One control period: read, map, solve, send. Returns the state (lockstep) or None.

        Args:
            lockstep: Wait for the state reflecting the command (a lockstep server).
        """
        self.stats.count("ticks")
        st = self.link.state()
        if st is not None and st.seq != self._last_state_seq:
            self._accept_state(st)
        elif (
            self._last_state_t and time.monotonic() - self._last_state_t > self.cfg.reconnect_gap_s
        ):
            self.stats.connected = False
        sample = self.device.read()
        if sample is None:
            self.stats.count("no_sample")
            self.device_stopped = self.last_sample is not None
            self._zero_feedback()
            return None
        self.device_stopped = False
        reason = sample.invalid_reason()
        if reason:
            self._ignore(reason)
            self._zero_feedback()
            return None
        self.last_sample = sample
        if not self._lease_ok(sample):
            self._zero_feedback()
            return None
        if not sample.enabled:
            self.stats.count("deadman")
            self._anchored = False
            self._zero_feedback()
            return None
        if not self._anchored:
            self._anchor(sample)
        tool_pos, tool_rot = self.mapping.map(sample.pos, sample.rot, sample.engaged)
        if not sample.engaged:
            self.stats.count("clutched")
            self._zero_feedback()  # the stylus moves freely while clutched
            return self._send(self.q_cmd, lockstep) if self.q_cmd is not None else None
        q = self._solve(np.asarray(tool_pos, float), np.asarray(tool_rot, float))
        if q is None:
            self._zero_feedback()
            return self._send(self.q_cmd, lockstep) if self.q_cmd is not None else None
        self.q_cmd = q
        self.tool_cmd = np.asarray(tool_pos, float)
        out = self._send(q, lockstep)
        self._feedback()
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
        self._q_ik = np.asarray(q, float).copy()
        self._anchored = True

    def _solve(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray | None:
        t0 = time.perf_counter()
        try:
            res = self.ik.track(pos, rot if self.cfg.track_orientation else None, q_init=self._q_ik)
        except TelesdmError as exc:
            self.stats.count("ik_rejected")
            log.warning("IK refused the target: %s", exc)
            return None
        if not res.converged and self.cfg.track_orientation:
            # The full pose is out of reach from this branch (joint limits, wrist singularity):
            # keep the tool tip where the operator wants it, with the orientation it can have.
            res_pos = self.ik.track(pos, None, q_init=self._q_ik)
            if res_pos.converged:
                self.stats.count("ik_position_only")
                res = res_pos
        self.stats.ik_ms.append((time.perf_counter() - t0) * 1e3)
        if not res.converged and res.pos_err_m > self.cfg.accept_pos_err_m:
            self.stats.count("ik_rejected")
            return None
        self._q_ik = np.asarray(res.q, float)
        return self._q_ik.copy()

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
        seq = self.link.send(q)
        with self._sent_lock:
            self._sent.append((seq, t0))
        self.stats.count("sent")
        return None

    def _zero_feedback(self, force: bool = False) -> None:
        """Stop rendering a force (sent only when one is rendered, or with ``force``)."""
        if force or self.force.any() or self.device.last_force.any():
            self.force = np.zeros(3)
            if self.device.is_connected:
                self.device.send_feedback(self.force)

    def _feedback(self) -> None:

        st = self.last_state
        if st is None or self.tool_cmd is None:
            self._zero_feedback()
            return
        f_world = force_feedback(
            self.tool_cmd,
            np.asarray(st.tool_pos, float),
            gain_n_per_m=self.cfg.force_gain_n_per_m,
            max_force_n=self.cfg.max_force_n,
        )
        self.force = f_world
        to_device = getattr(self.mapping, "to_device", None)
        f_dev = to_device(f_world) if to_device is not None else f_world
        self.device.send_feedback(np.asarray(f_dev, float))

    def _lease_ok(self, sample: StylusSample) -> bool:
        """Whether we hold the lease. Without it: acquire a free lease when the stylus moves,
        take it back from the assistance on the operator's gesture (see the module doc)."""
        if self.link.holds_lease:
            self._watch = None
            self._last_operator = self.link.client_id
            return True
        self.stats.count("no_lease")
        if self._watch is None:
            self._watch = _Watch()
            self._anchored = False
        w = self._watch
        st = self.last_state
        if st is not None and not st.controller:  # nobody holds the lease
            if w.armed:  # cancelled: the assistance gave the lease back since our last try
                self._try_lease(w, cancel=False)
            elif w.free_pos is None:
                w.free_pos = np.asarray(sample.pos, float).copy()
            elif sample.enabled and self._moved(sample, w.free_pos) > self.cfg.takeover_m:
                self._try_lease(w, cancel=False)  # the stylus moves: drive
            return False
        w.free_pos = None
        holder = self._assistance_holder()
        if not holder or not self._assistance_is_mine(holder):
            w.reset()  # an operator drives, or the assistance is another operator's
            return False
        if holder != w.assist_holder:
            # The assistance started (or a new one): gestures count from here.
            w.reset(holder, sample)
            return False
        if not w.armed:
            w.armed = self._asks_for_control(sample, w)
        if w.armed:
            self._try_lease(w, cancel=True)
        return False

    @staticmethod
    def _moved(sample: StylusSample, ref: np.ndarray) -> float:
        return float(np.linalg.norm(np.asarray(sample.pos, float) - ref))

    def _try_lease(self, w: _Watch, cancel: bool) -> None:
        """Ask for the lease (after cancelling the assistance), at most every
        ``takeover_retry_s``."""
        now = time.monotonic()
        if now - w.last_try < self.cfg.takeover_retry_s:
            return
        w.last_try = now
        if cancel:
            self.stats.count("takeover_tries")
            try:
                self.intent.cancel(timeout_s=0.5)
            except Exception:
                log.exception("assist cancel failed")
        rep = self.link.acquire(self.cfg.lease_ms, timeout_s=0.5)
        if rep.granted:
            if w.armed:
                log.info("took control back from the assistance")
                self.stats.count("takeovers")
            self._watch = None
            self._last_operator = self.link.client_id
            self.q_cmd = None

    def _assistance_holder(self) -> str:
        """Id of the lease holder if it is the assistance (seen in mode ``assist``), else ``""``."""
        st = self.last_state
        if st is None or not st.controller or st.controller == self.link.client_id:
            return ""
        return st.controller if self._roles.get(st.controller) == "assist" else ""

    def _assistance_is_mine(self, holder: str) -> bool:
        """Whether the assistance ``holder`` took over from this operator: this loop drove
        last (it yielded to it), or -- when this loop has not driven since it started (it
        joined while the assistance ran) -- the service says this client accepted it (asked
        once per assistance; no answer counts as not mine)."""
        if self._last_operator is not None:
            return self._last_operator == self.link.client_id
        if self._owner_check is None or self._owner_check[0] != holder:
            try:
                rep = self.intent.query_status(timeout_s=0.5)
            except Exception:
                log.exception("assist status query failed")
                rep = None
            mine = rep is not None and rep.state == "running" and rep.client in self._principals
            self._owner_check = (holder, mine)
        return self._owner_check[1]

    def acts_for(self, client_id: str) -> None:
        """Count ``client_id``'s accepts as this operator's (a viewer that accepts offers for
        the loop it shows)."""
        self._principals.add(client_id)

    def _asks_for_control(self, sample: StylusSample, w: _Watch) -> bool:
        """The take-over gesture of this device, since the assistance started."""
        if self.device.takeover_gesture == "press":
            if not sample.enabled:
                w.released = True
            return sample.enabled and w.released  # a fresh press of the enable button
        assert w.pos is not None
        return sample.enabled and self._moved(sample, w.pos) > self.cfg.takeover_m


@dataclass
class _Watch:
    """What a loop without the lease has seen since the assistance started.

    Attributes:
        free_pos: Stylus position when the lease was first seen free (``None`` while held).
        assist_holder: The assistance's client id, ``""`` while no assistance holds the lease.
        pos: Stylus position when the assistance started, shape (3,), metres.
        released: The enable button has been up since then (the ``press`` gesture).
        armed: The operator asked for control back; attempts repeat until granted.
        last_try: ``time.monotonic()`` of the last attempt.
    """

    free_pos: np.ndarray | None = None
    assist_holder: str = ""
    pos: np.ndarray | None = None
    released: bool = False
    armed: bool = False
    last_try: float = -np.inf

    def reset(self, holder: str = "", sample: StylusSample | None = None) -> None:
        self.assist_holder = holder
        self.pos = None if sample is None else np.asarray(sample.pos, float).copy()
        self.released = sample is not None and not sample.enabled
        self.armed = False
        self.last_try = -np.inf
