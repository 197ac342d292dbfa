"""The teleop loop: stylus -> mapping (clutch) -> gradient-descent IK -> joint command -> server.

Every control tick (default 100 Hz) :class:`TeleopLoop` reads the device, maps the stylus pose
into the robot's tool frame (:class:`~telesdm.kinematics.StylusMapping`, with the clutch),
solves the gradient-descent IK warm-started from the last solution
(:meth:`~telesdm.kinematics.GradientDescentIK.track`), sends the joint target through a
:class:`~telesdm.server.link.RobotLink`, and renders the force feedback of the thesis'
position-position architecture (commanded minus actual tool position) on the stylus.

Safety and bad input, by rule:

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
- **Lease**: acquired at start and renewed by the link; if another controller holds it (the
  intention service completing the task), the loop watches, and moving the stylus by more than
  ``takeover_m`` cancels the assistance and takes the lease back.
- **Server restart**: a gap in the state stream (or a state counter going backwards) marks the
  link disconnected; when states resume the loop re-anchors at the new arm pose and the link
  re-acquires the lease (:class:`~telesdm.server.link.RobotLink` does that in the background).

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
from telesdm.server.protocol import ArmState

if TYPE_CHECKING:
    from telesdm.kinematics import RobotModel
    from telesdm.memory.intent_client import IntentClient
    from telesdm.server.link import RobotLink

__all__ = ["TeleopConfig", "TeleopLoop", "TeleopStats"]

log = logging.getLogger(__name__)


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
    reconnect_gap_s: float = field(
        default=0.5, metadata={"help": "no state this long: the server is gone"}
    )
    step_timeout_s: float = field(default=1.0, metadata={"help": "lockstep: wait for the state"})
    acquire_on_start: bool = field(
        default=True,
        metadata={"help": "take the lease at start (else when the stylus first moves)"},
    )

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError("rate_hz", self.rate_hz, "must be > 0")
        if not self.accept_pos_err_m > 0:
            raise ConfigError("accept_pos_err_m", self.accept_pos_err_m, "must be > 0")


@dataclass
class TeleopStats:
    """What the loop did, for the viewer, the health message and the tests.

    Attributes:
        counters: ``ticks``, ``sent``, ``no_sample``, ``invalid_sample``, ``deadman``,
            ``clutched``, ``ik_rejected``, ``no_lease``, ``reconnects``, ``takeovers``.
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
        from telesdm.kinematics import GradientDescentIK, MappingConfig, RobotModel, StylusMapping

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
        self._q_ik: np.ndarray | None = None
        self._anchored = False
        self._was_engaged = False
        self._lease_lost_at: np.ndarray | None = None
        # (seq, perf_counter at send) of the commands in flight, oldest first: appended on the
        # loop thread, consumed on the link's state thread.
        self._sent: deque[tuple[int, float]] = deque(maxlen=200)
        self._sent_lock = threading.Lock()
        self._last_state_t = 0.0
        self._last_rx = 0.0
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
        """Connect the device, wait for the server and its first state, acquire the lease.

        Also makes :attr:`intent` now, so a first take-over does not wait for its import.
        """
        self.device.connect()
        _ = self.intent
        if not self.link.wait_for_server(timeout_s):
            raise TelesdmError(f"no robot server for {self.link.robot!r} within {timeout_s} s")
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
        self._accept_state(st)

    def start(self) -> TeleopLoop:
        """:meth:`begin`, then run the loop at ``rate_hz`` in a background thread."""
        self.begin()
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
            from telesdm.memory.intent_client import IntentClient

            self._intent = IntentClient(self.link.session, self.link.robot, self.link.client_id)
        return self._intent

    def yield_lease(self) -> None:
        """Give the lease away (e.g. to the intention service's completion). The loop then
        watches; moving the stylus by ``takeover_m`` takes control back."""
        if self.link.holds_lease:
            self.link.release()
        self._lease_lost_at = None
        self._anchored = False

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
        except Exception:
            log.exception("teleop loop died")

    # -- states ------------------------------------------------------------------------------
    def _on_state(self, st: ArmState) -> None:
        now = time.monotonic()
        if self._last_rx and now - self._last_rx > self.cfg.reconnect_gap_s:
            self._server_gap = True
        self._last_rx = now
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
            return None
        self.device_stopped = False
        reason = sample.invalid_reason()
        if reason:
            self._ignore(reason)
            return None
        self.last_sample = sample
        if not self._lease_ok(sample):
            return None
        if not sample.enabled:
            self.stats.count("deadman")
            self._anchored = False
            return None
        if not self._anchored:
            self._anchor(sample)
        tool_pos, tool_rot = self.mapping.map(sample.pos, sample.rot, sample.engaged)
        if not sample.engaged:
            self.stats.count("clutched")
            return self._send(self.q_cmd, lockstep) if self.q_cmd is not None else None
        q = self._solve(np.asarray(tool_pos, float), np.asarray(tool_rot, float))
        if q is None:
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

    def _feedback(self) -> None:
        from telesdm.kinematics import force_feedback

        st = self.last_state
        if st is None or self.tool_cmd is None:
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
        """Whether we hold the lease; take it back from assistance when the stylus moves."""
        if self.link.holds_lease:
            self._lease_lost_at = None
            return True
        self.stats.count("no_lease")
        if self._lease_lost_at is None:
            self._lease_lost_at = np.asarray(sample.pos, float).copy()
            self._anchored = False
            return False
        moved = float(np.linalg.norm(np.asarray(sample.pos) - self._lease_lost_at))
        if moved > self.cfg.takeover_m and sample.enabled:
            self._take_over()
        return False

    def _take_over(self) -> None:
        """Cancel the assistance (if any answers) and ask for the lease."""
        try:
            self.intent.cancel(timeout_s=0.5)
        except Exception:
            log.exception("assist cancel failed")
        rep = self.link.acquire(self.cfg.lease_ms, timeout_s=0.5)
        if rep.granted:
            log.info("took control back from %r", rep.holder or "assistance")
            self.stats.count("takeovers")
            self._lease_lost_at = None
            self.q_cmd = None
