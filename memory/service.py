"""``telesdm intent``: the live intention service (thesis Sect. 7.4.4, Algorithm 3, Fig. 7.6).

Usage::

    telesdm intent --connect tcp/127.0.0.1:7447
    telesdm intent --memory ~/.cache/telesdm/intent/memory.tsdm --publish-hz 20

It subscribes to the robot's state, tracks the joint trajectory with the multi-SDM classifier
and publishes an :class:`~telesdm.server.protocol.IntentEstimate` at ``publish_hz`` on
``Keys.intent``; the queryable ``Keys.intent_query`` answers the current estimate and, with
``?history=N``, the last N. When the tracker is decided it offers to complete (``offer``);
an :class:`~telesdm.server.protocol.AssistRequest` ``accept`` on ``Keys.assist`` makes it take
the lease (``role="assist"``) and stream the SDM's completion, smooth and velocity-limited, one
target per control period; it hands control back on ``cancel`` (the operator's
:class:`~telesdm.client.teleop.TeleopLoop` sends it when the stylus moves more than its
``takeover_m``, then takes the lease back), when the lease is lost, or at the end, and reports
on ``Keys.assist_status`` whether the task's object was touched from its required side.
Joint commands other peers publish meanwhile are not the service's business: the server refuses
them (they lack the lease token) and they do not end the completion.

The memory lives in ``memory`` (a :class:`~telesdm.memory.intent_store.MemoryStore`: a
corrupt file is refused and the last good copy used). Without one it is trained from the
recorded data set, which is recorded first (a few minutes, as ``telesdm record``) if missing. Demonstrations the viewer saves (:func:`telesdm.client.dataset.default_demo_dir`)
are learnt as they appear, and so are completions that succeeded; the memory is saved after each.
A new trajectory starts whenever the arm comes back to rest near its home pose.
"""

from __future__ import annotations

import collections
import copy
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.memory.classifier import MultiSDMClassifier
from telesdm.memory.intent_assist import AssistRun, CompletionPlan, plan_path
from telesdm.memory.intent_demos import DemoWatcher
from telesdm.memory.intent_store import MemoryStore
from telesdm.memory.tracker import Estimate
from telesdm.server.bus import DEFAULT_ENDPOINT, BusConfig, open_session, zenoh
from telesdm.server.protocol import (
    ArmState,
    AssistReply,
    AssistRequest,
    IntentEstimate,
    Keys,
    ProtocolError,
    decode,
    encode,
    now_ns,
)

__all__ = ["IntentConfig", "IntentService", "main"]

log = logging.getLogger(__name__)


def _default_memory() -> Path:
    from telesdm.client.dataset import default_cache_dir

    return default_cache_dir() / "intent" / "memory.tsdm"


@dataclass(frozen=True, kw_only=True)
class IntentConfig:
    """Settings of the intention service.

    There is no takeover threshold here: the one threshold is the operator's teleop loop's
    :attr:`~telesdm.client.teleop.TeleopConfig.takeover_m` (metres of stylus motion), which
    cancels the completion and takes the lease back.
    """

    bus: BusConfig = field(default_factory=BusConfig)
    memory: Path | None = field(
        default=None, metadata={"help": "memory file (default: <cache>/intent/memory.tsdm)"}
    )
    data: Path | None = field(
        default=None, metadata={"help": "data set to train from when there is no memory yet"}
    )
    demos: Path | None = field(
        default=None, metadata={"help": "folder of taught demonstrations to learn (default: cache)"}
    )
    publish_hz: float = field(default=20.0, metadata={"help": "estimate publication rate"})
    history: int = field(default=600, metadata={"help": "estimates kept for history queries"})
    speed_scale: float = field(
        default=0.3, metadata={"help": "completion speed as a share of the joint speed limits"}
    )
    accel_rad_s2: float = field(
        default=2.0,
        metadata={"help": "joint acceleration limit of the completion, rad/s^2 (every joint)"},
    )
    home_rad: float = field(
        default=0.05, metadata={"help": "distance to home that starts a new trajectory"}
    )
    lease_ms: int = field(
        default=2000,
        metadata={
            "help": "control lease asked for while completing, ms (renewed every quarter of it;"
            " the server may shorten it): how long the arm stays claimed if the service dies"
        },
    )
    lease_wait_s: float = field(
        default=3.0, metadata={"help": "how long an accepted completion waits for the lease"}
    )
    record_if_missing: bool = field(
        default=True,
        metadata={
            "help": "record the data set (telesdm record) if there is neither memory nor data"
        },
    )
    modalities: tuple[str, ...] = field(
        default=("joints",),
        metadata={"help": "state features the memory uses: joints (the thesis), tool_pose"},
    )
    learn_confirmed: bool = field(
        default=True, metadata={"help": "learn trajectories whose completion succeeded"}
    )

    def __post_init__(self) -> None:
        if not self.publish_hz > 0:
            raise ConfigError("publish_hz", self.publish_hz, "must be > 0")
        if not self.lease_ms > 0:
            raise ConfigError("lease_ms", self.lease_ms, "must be > 0")
        if not (self.accel_rad_s2 > 0 and np.isfinite(self.accel_rad_s2)):
            raise ConfigError("accel_rad_s2", self.accel_rad_s2, "must be > 0 and finite")
        if not 0 < self.speed_scale <= 1:
            raise ConfigError("speed_scale", self.speed_scale, "must be in (0, 1]")
        if (
            not self.modalities
            or self.modalities[0] != "joints"
            or not set(self.modalities) <= {"joints", "tool_pose"}
        ):
            raise ConfigError("modalities", self.modalities, "joints first, optionally tool_pose")


class IntentService:
    """The live intention service; a context manager (``start``/``stop``).

    Args:
        cfg: Its settings.
        session: A Zenoh session to use (the demo's); ``None`` opens one from ``cfg.bus``.
        classifier: A fitted classifier to use instead of the memory file.
    """

    def __init__(
        self,
        cfg: IntentConfig,
        session: zenoh.Session | None = None,
        classifier: MultiSDMClassifier | None = None,
    ) -> None:
        self.cfg = cfg
        self.keys = Keys(cfg.bus.robot)
        self._own_session = session is None
        self._session = session
        self.store = MemoryStore(cfg.memory or _default_memory())
        self.clf = classifier
        self._lock = threading.RLock()
        self._learn_lock = threading.Lock()  # one learner at a time
        self._runner: threading.Thread | None = None
        self._completed = False
        self._stop = threading.Event()
        self._history: collections.deque[IntentEstimate] = collections.deque(maxlen=cfg.history)
        self._seq = 0
        self._est: Estimate | None = None
        self._tracker: Any = None
        self._traj: list[np.ndarray] = []
        self._left_home = False
        self._assist: AssistRun | None = None
        self._assist_task = ""
        self._touched_ok = False
        self._cancel = ""
        self._busy = False
        self._threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self.link: Any = None
        self.last_plan: CompletionPlan | None = None
        """The latest completion's keyframes and path (for logs and tests)."""
        self.scene: Any = None

    # -------------------------------------------------------------------------- lifecycle

    def __enter__(self) -> IntentService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> IntentService:
        """Load (or train) the memory, join the bus and start publishing."""
        from telesdm.server.link import RobotLink
        from telesdm.server.scene import Scene

        if self.clf is None:
            self.clf = self.load_memory()
        width = 6 + (7 if "tool_pose" in self.cfg.modalities else 0)
        if self.clf.n_features_in_ != width:
            raise ConfigError(
                "modalities",
                self.cfg.modalities,
                f"the memory expects {self.clf.n_features_in_} features, these give {width}",
            )
        if self._session is None:
            self._session = open_session(self.cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,)))
        s = self._session
        self.link = RobotLink(s, robot=self.cfg.bus.robot, client_id=None, role="assist")
        self._pub = s.declare_publisher(self.keys.intent)
        self._status_pub = s.declare_publisher(self.keys.assist_status)
        self._declared += [
            self._pub,
            self._status_pub,
            s.declare_queryable(self.keys.intent_query, self._on_query),
            s.declare_queryable(self.keys.assist, self._on_assist),
            s.liveliness().declare_token(self.keys.alive("intent", self.link.client_id)),
        ]
        self._q_home: np.ndarray | None = None
        try:
            info = self.link.info(timeout_s=5.0)
            self.scene = Scene.from_dict(info.scene)
            self._q_home = np.asarray(info.q_home, dtype=float)
        except Exception as exc:  # estimates still work; the scene is fetched again on accept
            log.warning("no info from the server yet (%s); home = the first state seen", exc)
            self.scene = None
        self._reset_tracker()
        self.link.on_state(self._on_state)
        self._watcher = DemoWatcher(self.cfg.demos, self.store, self.cfg.modalities)
        for target, name in ((self._publish_loop, "intent-pub"), (self._demo_loop, "intent-demos")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("intention service up: tasks %s", list(self.clf.classes_))
        return self

    def stop(self) -> None:
        """Stop the threads, give the lease back, close what it opened."""
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        if self._assist is not None:
            self._assist.join(2.0)
        if self._runner is not None:
            self._runner.join(3.0)
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared.clear()
        if self.link is not None:
            try:
                if self.link.holds_lease:
                    self.link.release()
            finally:
                self.link.close()
        if self._own_session and self._session is not None:
            self._session.close()
            self._session = None

    def serve_forever(self) -> None:
        """Block until interrupted."""
        while not self._stop.wait(0.5):
            pass

    def load_memory(self) -> MultiSDMClassifier:
        """The stored memory (the last good copy if the file is refused), or one trained (and
        saved) from the data set, recorded first if missing and ``record_if_missing``."""
        clf = self.store.load()
        if clf is not None:
            log.info("memory loaded from %s: %s", self.store.path, list(clf.classes_))
            return clf
        from telesdm.client.dataset import DatasetError, default_dataset_dir, generate_dataset
        from telesdm.memory.intent_data import blocks_for, load_demos

        try:
            demos = load_demos(self.cfg.data, self.cfg.modalities)
        except DatasetError:
            if not self.cfg.record_if_missing:
                raise
            out = self.cfg.data or default_dataset_dir()
            log.info("no data set in %s: recording it with the scripted operators", out)
            generate_dataset(out, progress=sys.stderr.isatty())  # its own session and server
            demos = load_demos(out, self.cfg.modalities)
        blocks = blocks_for(self.cfg.modalities) if len(self.cfg.modalities) > 1 else None
        clf = MultiSDMClassifier(blocks=blocks).fit(
            [d.x for d in demos], [d.task for d in demos], groups=[d.operator for d in demos]
        )
        self.store.save(clf)
        log.info("memory trained on %d demonstrations, saved to %s", len(demos), self.store.path)
        return clf

    # ---------------------------------------------------------------------------- tracking

    def _reset_tracker(self) -> None:
        assert self.clf is not None
        with self._lock:
            self._tracker = self.clf.tracker()
            self._traj = []
            self._est = self._tracker.estimate
            self._left_home = False
            self._completed = False

    def _on_state(self, st: ArmState) -> None:
        q = np.asarray(st.q, dtype=float)
        if self._q_home is None:
            self._q_home = q.copy()
        with self._lock:
            if self._busy:
                self._check_touch(st)
            d_home = float(np.max(np.abs(q - self._q_home)))
            at_rest = float(np.max(np.abs(st.dq))) < 0.02
            if self._left_home and d_home < self.cfg.home_rad and at_rest and not self._assisting:
                self._reset_tracker()
            if d_home > 2 * self.cfg.home_rad:
                self._left_home = True
            x = _features(st, self.cfg.modalities)
            self._traj.append(x)
            self._est = self._tracker.update(x)

    @property
    def _assisting(self) -> bool:
        return self._busy

    def _check_touch(self, st: ArmState) -> bool:
        if self.scene is not None and st.touched and self._assist_task in self.scene.task_names:
            if self.scene.task_done(self._assist_task, st.touched, st.side):
                self._touched_ok = True
        return self._touched_ok

    def _message(self) -> IntentEstimate:
        assert self.clf is not None
        with self._lock:
            est = self._est
            assert est is not None
            self._seq += 1
            offer = bool(est.decided and not est.unknown and not self._assisting)
            offer = offer and not self._completed
            return IntentEstimate(
                robot=self.cfg.bus.robot,
                seq=self._seq,
                stamp_ns=now_ns(),
                classes=[str(c) for c in self._tracker.classes],  # its memory's, see learn
                proba=est.proba.astype(np.float32),
                belief=est.belief.astype(np.float32),
                label=est.label,
                confidence=est.confidence,
                progress=est.progress,
                decided=est.decided,
                unknown=est.unknown,
                novelty=min(est.novelty, 1e6),
                offer=offer,
            )

    def _publish_loop(self) -> None:
        period = 1.0 / self.cfg.publish_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                msg = self._message()
                self._history.append(msg)
                self._pub.put(encode(msg))
            except Exception:
                log.exception("publishing the estimate failed")
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            n = 0
            params = str(query.parameters) if query.parameters is not None else ""
            for part in params.split(";"):
                if part.startswith("history="):
                    n = max(0, int(part.split("=", 1)[1]))
            msgs = list(self._history)[-n:] if n else []
            if not msgs:
                msgs = [self._message()]
            for msg in msgs:
                query.reply(self.keys.intent_query, encode(msg))
        except Exception:
            log.exception("intent query failed")

    # ---------------------------------------------------------------------------- assisting

    def _reply(
        self, state: str, task: str = "", success: bool = False, detail: str = ""
    ) -> AssistReply:
        """An answer to a request that changes nothing (not published)."""
        self._seq += 1
        return AssistReply(
            robot=self.cfg.bus.robot,
            seq=self._seq,
            stamp_ns=now_ns(),
            state=state,
            task=task,
            success=success,
            detail=detail,
        )

    def _status(
        self, state: str, task: str = "", success: bool = False, detail: str = ""
    ) -> AssistReply:
        """A change of the completion's state: published on ``Keys.assist_status``."""
        rep = self._reply(state, task, success, detail)
        try:
            self._status_pub.put(encode(rep))
        except Exception:
            log.exception("assist status not published")
        return rep

    def _on_assist(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload
            req = decode(payload.to_bytes() if payload is not None else b"", AssistRequest)
            rep = self._handle_assist(req)
        except ProtocolError as exc:
            rep = self._reply("failed", detail=f"bad request: {exc.reason}")
        except Exception as exc:
            log.exception("assist request failed")
            rep = self._reply("failed", detail=str(exc))
        query.reply(self.keys.assist, encode(rep))

    def _handle_assist(self, req: AssistRequest) -> AssistReply:
        assert self.clf is not None
        if req.action == "cancel":
            if self._assisting:
                self._cancel = "cancelled by " + req.client
                # Published as ``cancelled`` once the lease is given back (the run's end).
                return self._reply("cancelled", self._assist_task, detail=self._cancel)
            return self._reply("idle", detail="nothing to cancel")
        if req.action != "accept":
            return self._reply("failed", detail=f"unknown action {req.action!r}")
        with self._lock:  # check and claim at once: two tabs may accept together
            est = self._est
            if self._assisting:
                return self._reply("running", self._assist_task, detail="already running")
            if est is None or not est.decided or est.unknown or self._completed:
                return self._reply("failed", detail="nothing is offered")
            if req.task and req.task != est.label:
                return self._reply("failed", req.task, detail=f"the offer is {est.label!r}")
            self._assist_task = est.label
            self._touched_ok = False
            self._cancel = ""
            self._busy = True
        runner = threading.Thread(
            target=self._run_assist_safely, args=(est.label,), name="intent-assist", daemon=True
        )
        self._runner = runner
        runner.start()
        return self._status("running", est.label, detail="taking the lease")

    def _run_assist_safely(self, task: str) -> None:
        """Run the completion; whatever fails, give the lease back and report ``failed``."""
        try:
            self._run_assist(task)
        except Exception as exc:
            if self._stop.is_set():
                log.info("completion of %s ended by the shutdown (%s)", task, exc)
                return
            log.exception("completing %s failed", task)
            try:
                self.link.release()
            except Exception:
                log.exception("lease release failed")
            self._busy = False
            self._status("failed", task, detail=f"{type(exc).__name__}: {exc}")

    def _run_assist(self, task: str) -> None:
        """Take the lease (the operator's client gives it up on accept), plan, stream, report."""
        assert self.clf is not None
        deadline = time.monotonic() + self.cfg.lease_wait_s
        rep = self.link.acquire(duration_ms=self.cfg.lease_ms)
        while not rep.granted and time.monotonic() < deadline and not self._stop.is_set():
            time.sleep(0.05)
            rep = self.link.acquire(duration_ms=self.cfg.lease_ms)
        if not rep.granted:
            self._busy = False
            self._status("failed", task, detail=f"lease refused: {rep.reason} {rep.holder}")
            return
        info = self.link.info(timeout_s=2.0)
        if self.scene is None and info.scene:
            from telesdm.server.scene import Scene

            self.scene = Scene.from_dict(info.scene)  # the server came up after the service
        with self._lock:
            prefix = np.asarray(self._traj)
        keyframes = self.clf.complete(prefix, task)[:, :6]  # the joints lead the columns
        if not np.isfinite(keyframes).all():
            raise ValueError(f"the memory's completion of {task} is not finite")
        keyframes = np.clip(keyframes, np.asarray(info.q_min), np.asarray(info.q_max))
        dt = 1.0 / max(info.state_rate_hz, 1.0)
        q_start = prefix[-1, :6]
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
            self._send_and_wait,
            path,
            int(0.5 / dt),
            self._check_touch,
            self._should_stop,
            period_s=dt,
        )
        self._assist = run
        run.start()
        self._finish(run)

    def _send_and_wait(self, q: np.ndarray) -> ArmState | None:
        # Pace by the server's states (one per control period, in lockstep one per command).
        # Not by ``cmd_seq``: that counts the commands of whichever client sent the last one.
        last = self.link.state()
        self.link.send(q)
        return self.link.wait_state(after_seq=None if last is None else last.seq, timeout_s=0.5)

    def _should_stop(self) -> str | None:
        if self._stop.is_set():
            return "service stopping"
        if self._cancel:
            return self._cancel
        if not self.link.holds_lease:
            return "lease lost"
        return None

    def _finish(self, run: AssistRun) -> None:
        assert self.clf is not None
        run.join()
        task = self._assist_task
        try:
            self.link.release()
        except Exception:
            log.exception("lease release failed")
        with self._lock:
            self._busy = False
            self._completed = True  # no new offer before the arm is back home
        if run.result == "done":
            success = self._touched_ok
            if success and self.cfg.learn_confirmed:
                try:
                    with self._lock:
                        traj = np.asarray(self._traj)
                    self.learn([traj], [task])
                except Exception:
                    log.exception("learning the confirmed trajectory failed")
            self._status("done", task, success=success, detail="" if success else "not touched")
        elif run.result in ("cancelled", "failed"):
            self._status(run.result, task, detail=run.detail)
        else:
            self._status("failed", task, detail=f"ended as {run.result!r}: {run.detail}")

    def learn(self, X: list[np.ndarray], y: list[str]) -> MultiSDMClassifier:
        """Learn trajectories into a copy of the memory, save it, then swap it in.

        The live path never waits for it: fitting and saving run outside the tracker lock, and
        only the swap takes it. The tracker of the trajectory under way keeps the memory it
        started with (its classes stay those of its estimates); the next trajectory's tracker
        uses the new one. Learners run one at a time, each from the latest memory. If learning
        or saving fails the memory in use is unchanged.

        Args:
            X: Trajectories, each an array of shape (n_steps_i, n_features).
            y: Task label of each (a new label adds a task).

        Returns:
            The new memory (now :attr:`clf`).
        """
        with self._learn_lock:
            # ``self.clf`` is replaced, never changed in place: copying it needs no lock.
            clf = copy.deepcopy(self.clf)
            assert clf is not None
            clf.partial_fit(X, y)
            self.store.save(clf)
            with self._lock:
                self.clf = clf
        return clf

    def _demo_loop(self) -> None:
        while not self._stop.wait(1.0):
            try:
                new = self._watcher.poll()
                if new and self.clf is not None:
                    self.learn([x for x, _ in new], [task for _, task in new])
                    self._watcher.mark_seen()  # only once learnt and saved
                    log.info("learnt %d taught demonstration(s)", len(new))
            except Exception:
                log.exception("learning demonstrations failed")


def _features(st: ArmState, modalities: tuple[str, ...]) -> np.ndarray:
    """The classifier's input from one state, in the column order of ``arm_features``."""
    parts = [np.asarray(st.q, dtype=float)]
    if "tool_pose" in modalities:
        parts += [np.asarray(st.tool_pos, dtype=float), np.asarray(st.tool_quat, dtype=float)]
    return np.concatenate(parts)


def main(cfg: IntentConfig) -> int:
    """Run the intention service until interrupted."""
    with IntentService(cfg) as svc:
        svc.serve_forever()
    return 0
