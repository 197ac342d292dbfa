"""The intention service on the bus: a thin Zenoh adapter around :mod:`telesdm.intent.live`.

It declares the entities (estimate publisher, history queryable, assist queryable and status
publisher, liveliness token), feeds the robot's states and the assist requests to a
:class:`~telesdm.intent.live.LiveIntent`, publishes what it returns, logs each offer, accept and
completion, and runs three threads: estimates at ``publish_hz``, the server's ``info`` until it
answers, and the taught demonstrations to learn. For a user: ``docs/intention.md``.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from telesdm.intent.arm import modalities_of
from telesdm.intent.assist.completion import CompletionRunner
from telesdm.intent.assist.plan import CompletionPlan
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig, default_memory_path
from telesdm.intent.demos import DemoWatcher
from telesdm.intent.learning import Recorder, learnt_copy, load_or_train
from telesdm.intent.live import LiveIntent, Reply
from telesdm.intent.store import MemoryStore
from telesdm.protocol import (
    ArmState,
    AssistReply,
    AssistRequest,
    Headers,
    IntentEstimate,
    Keys,
    ProtocolError,
    decode,
    encode,
    now_ns,
)
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, open_session, zenoh
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene

__all__ = ["IntentService"]

log = logging.getLogger(__name__)

WAIT_LOG_PERIOD_S = 10.0
"""How often the service says that no state came from the robot server yet."""

LAG_WARN_S = 1.0
"""A warning says so when the service tracks states older than this, seconds."""

INFO_RETRY_S = 2.0
"""How often the service asks a silent server for its ``info`` (not a busy retry)."""


class IntentService:
    """The live intention service; a context manager (``start``/``stop``).

    Args:
        cfg: Its settings.
        session: A Zenoh session to use (the demo's); ``None`` opens one from ``cfg.bus``.
        classifier: A fitted classifier to use instead of the memory file (not changed: what
            the service learns goes into copies, see :meth:`learn`).
        record: Records the data set when there is neither a memory nor a data set (the app
            passes :func:`telesdm.recording.record_dataset`); ``None`` makes that an error.

    Attributes:
        store: Where the memory is saved.
        link: The service's robot link (``role="assist"``), made by :meth:`start`.
        completion: The completion runner (:class:`~telesdm.intent.assist.completion.CompletionRunner`).
        live: The live path (:class:`~telesdm.intent.live.LiveIntent`), made by :meth:`start`.
    """

    def __init__(
        self,
        cfg: IntentConfig,
        session: zenoh.Session | None = None,
        classifier: MultiSDMClassifier | None = None,
        record: Recorder | None = None,
    ) -> None:
        self.cfg = cfg
        self.keys = Keys(cfg.bus.robot)
        self._own_session = session is None
        self._session = session
        self.store = MemoryStore(cfg.memory or default_memory_path())
        self._clf = classifier
        self.modalities: tuple[str, ...] = tuple(cfg.modalities)  # the memory's, once loaded
        self._record = record
        self._learn_lock = threading.Lock()  # one learner at a time
        self._stop = threading.Event()
        self._headers = Headers(cfg.bus.robot)  # estimates and statuses, from several threads
        self._history: collections.deque[IntentEstimate] = collections.deque(maxlen=cfg.history)
        self._threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self._have_info = False  # the server answered ``info`` (scene, home pose)
        self._where = ""  # the endpoints, for log lines
        self._offered = ""  # the task offered in the last published estimate (for the log)
        self.lag_s = 0.0
        """Age of the last state tracked (its server stamp to now), seconds."""
        self._next_lag_log = 0.0
        self.link: Any = None
        self.completion: CompletionRunner | None = None
        self.live: LiveIntent | None = None

    @property
    def clf(self) -> MultiSDMClassifier | None:
        """The memory in use (replaced, never changed in place, by :meth:`learn`)."""
        return self.live.clf if self.live is not None else self._clf

    @clf.setter
    def clf(self, clf: MultiSDMClassifier) -> None:
        if self.live is not None:
            self.live.use(clf)
        self._clf = clf

    @property
    def last_plan(self) -> CompletionPlan | None:
        """The latest completion's keyframes and path (for logs and tests)."""
        return self.completion.last_plan if self.completion is not None else None

    # -------------------------------------------------------------------------- lifecycle

    def __enter__(self) -> IntentService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> IntentService:
        """Load (or train) the memory, join the bus and start publishing.

        If anything in it fails or is interrupted (Ctrl-C, SIGTERM), what it opened is closed
        again (:meth:`stop`) before the exception propagates: an open Zenoh session's threads
        would otherwise keep the process from exiting.
        """
        try:
            self._start()
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self) -> None:
        clf = self._clf if self._clf is not None else self.load_memory()
        self.modalities = modalities_of(clf, self.cfg.modalities)  # before joining the bus
        if self.modalities != tuple(self.cfg.modalities):
            log.info("the memory stores %s: reading the states as such", self.modalities)
        self._clf = clf
        bus = self.cfg.bus
        if self._session is None:
            bus = bus.or_default(connect=(DEFAULT_ENDPOINT,))
            self._session = open_session(bus)
        self._where = _where(bus)
        s = self._session
        self.link = RobotLink(s, robot=self.cfg.bus.robot, client_id=None, role="assist")
        self.completion = CompletionRunner(
            self.cfg, self.link, self._trajectory, self._report, self._on_completion_end, self._stop
        )
        self.live = LiveIntent(
            clf,
            self.completion,
            modalities=self.modalities,
            home_rad=self.cfg.home_rad,
        )
        self._pub = s.declare_publisher(self.keys.intent)
        self._status_pub = s.declare_publisher(self.keys.assist_status)
        self._declared += [
            self._pub,
            self._status_pub,
            s.declare_queryable(self.keys.intent_query, self._on_query),
            s.declare_queryable(self.keys.assist, self._on_assist),
            s.liveliness().declare_token(self.keys.alive("intent", self.link.client_id)),
        ]
        log.info("waiting for robot server %r at %s", self.cfg.bus.robot, self._where)
        self._have_info = False
        try:
            self._use_info(self.link.info(timeout_s=5.0))
        except Exception as exc:  # estimates still work; retried in the background, and on accept
            log.warning(
                "no info from robot server %r yet (%s); home = the first state seen until it"
                " answers",
                self.cfg.bus.robot,
                exc,
            )
        self.link.on_state(self._on_state)
        self._watcher = DemoWatcher(self.cfg.demos, self.store, self.modalities)
        for target, name in (
            (self._publish_loop, "intent-pub"),
            (self._demo_loop, "intent-demos"),
            (self._server_loop, "intent-server"),
        ):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("intention service up: tasks %s", list(clf.classes_))

    def _use_info(self, info: Any) -> None:
        """Take the scene and the home pose from the server's ``info``."""
        if self.completion is not None and self.completion.scene is None and info.scene:
            self.completion.scene = Scene.from_dict(info.scene)
        if self.live is not None:
            self.live.set_home(info.q_home)
        self._have_info = True

    def _server_loop(self) -> None:
        """Until the server has answered ``info`` and sent a state: ask for ``info`` again, and
        say every :data:`WAIT_LOG_PERIOD_S` that no state came yet (and where it is expected)."""
        next_log = time.monotonic() + WAIT_LOG_PERIOD_S
        next_info = time.monotonic()
        while not self._stop.is_set():
            got_state = self.link.state() is not None
            if got_state and self._have_info:
                return
            if not self._have_info and time.monotonic() >= next_info:
                next_info = time.monotonic() + INFO_RETRY_S
                try:
                    self._use_info(self.link.info(timeout_s=0.5))
                    log.info("robot server %r answered", self.cfg.bus.robot)
                except Exception:
                    pass
            if not got_state and time.monotonic() >= next_log:
                log.warning(
                    "still no state from robot %r at %s (is its server running?)",
                    self.cfg.bus.robot,
                    self._where,
                )
                next_log = time.monotonic() + WAIT_LOG_PERIOD_S
            self._stop.wait(0.5)

    def stop(self) -> None:
        """Stop the threads, give the lease back, close what it opened."""
        self._stop.set()  # safe on a half-started service: it closes what exists
        for t in self._threads:
            t.join(2.0)
        self._threads.clear()
        if self.completion is not None:
            self.completion.join(3.0)
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared.clear()
        try:
            if self.link is not None:
                try:
                    if self.link.holds_lease:
                        self.link.release()
                finally:
                    self.link.close()
        finally:
            if self._own_session and self._session is not None:
                session, self._session = self._session, None
                session.close()

    def serve_forever(self) -> None:
        """Block until interrupted."""
        while not self._stop.wait(0.5):
            pass

    def load_memory(self) -> MultiSDMClassifier:
        """The stored memory, or one trained on the data set (:func:`load_or_train`)."""
        return load_or_train(self.cfg, self.store, self._record)

    # ---------------------------------------------------------------------------- tracking

    def _trajectory(self) -> np.ndarray:
        """The features observed since the trajectory began, shape (n_steps, n_features)."""
        assert self.live is not None
        return self.live.trajectory()

    def _on_state(self, st: ArmState) -> None:
        if self.live is not None:
            self.live.observe(st)
            self.lag_s = max(0.0, (now_ns() - st.stamp_ns) * 1e-9)
            if self.lag_s > LAG_WARN_S and time.monotonic() >= self._next_lag_log:
                self._next_lag_log = time.monotonic() + WAIT_LOG_PERIOD_S
                log.warning(
                    "%.1f s behind the robot's state stream (the machine is loaded?)", self.lag_s
                )

    def _message(self) -> IntentEstimate:
        assert self.live is not None
        snap = self.live.snapshot()
        est = snap.estimate
        return IntentEstimate(
            **self._headers.next(),
            classes=snap.classes,  # its memory's, see learn
            proba=est.proba.astype(np.float32),
            belief=est.belief.astype(np.float32),
            label=snap.label,  # live.leading_task: the one "current best task"
            confidence=est.confidence,
            progress=est.progress,
            decided=est.decided,
            unknown=est.unknown,
            novelty=min(est.novelty, 1e6),
            offer=snap.offer,
            trajectory=snap.trajectory,  # a new id with every new trajectory
            keyframes=est.n_keyframes,
            reason=est.reason,  # "" exactly when decided
        )

    def _publish_loop(self) -> None:
        period = 1.0 / self.cfg.publish_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                msg = self._message()
                self._history.append(msg)
                self._pub.put(encode(msg))
                self._log_offer(msg)
            except Exception:
                log.exception("publishing the estimate failed")
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _log_offer(self, msg: IntentEstimate) -> None:
        """One log line when a task comes to be offered."""
        offered = msg.label if msg.offer else ""
        if offered and offered != self._offered:
            log.info(
                "offer: complete %r (confidence %.2f, progress %.0f %%)",
                offered,
                msg.confidence,
                100 * msg.progress,
            )
        self._offered = offered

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
        self,
        state: str,
        task: str = "",
        success: bool = False,
        detail: str = "",
        client: str = "",
    ) -> AssistReply:
        """An answer to a request that changes nothing (not published)."""
        return AssistReply(
            **self._headers.next(),
            state=state,
            task=task,
            success=success,
            detail=detail,
            client=client,
        )

    def _report(
        self, state: str, task: str = "", success: bool = False, detail: str = ""
    ) -> AssistReply:
        """A change of the run's state: published on ``Keys.assist_status``, naming who
        accepted it."""
        client = self.live.accepted_by if self.live is not None else ""
        if state == "running":
            log.info("accepted by %s: completing %r", client, task)
        elif state == "done":
            log.info("completion of %r done: %s", task, "task done" if success else "not done")
        else:
            log.info("completion of %r %s: %s", task, state, detail)
        rep = self._reply(state, task, success, detail, client=client)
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
        assert self.live is not None and self.completion is not None
        r: Reply = self.live.request(req)
        if r.claimed:
            self.completion.start(self.live.clf)
            return self._report(r.state, r.task, detail=r.detail)
        if r.learn is not None:
            self._learn_in_background(r.learn, r.task, req.client)
        return self._reply(r.state, r.task, r.success, r.detail, r.client)

    def _learn_in_background(self, x: np.ndarray, task: str, client: str) -> None:
        """Learn one trajectory the operator named (a ``learn`` request) without holding up
        the queryable: a new name becomes a new SDM (Sect. 7.6), used from the next
        trajectory on."""

        def learn() -> None:
            try:
                new = task not in {str(c) for c in self.clf.classes_} if self.clf else False
                clf = self.learn([x], [task])
                log.info(
                    "learnt %s %r from %s's trajectory (%d states); tasks now %s",
                    "new task" if new else "more of",
                    task,
                    client,
                    len(x),
                    list(clf.classes_),
                )
            except Exception:
                log.exception("learning the trajectory named %r failed", task)

        t = threading.Thread(target=learn, name="intent-learn-named", daemon=True)
        t.start()

    def _on_completion_end(self, task: str, result: str, success: bool) -> None:
        """A completion that streamed has ended and the lease is back: no new offer before
        the arm is home again; learn the trajectory if the task was done."""
        assert self.live is not None
        self.live.completion_ended()
        if result == "done" and success and self.cfg.learn_confirmed:
            try:
                self.learn([self._trajectory()], [task])
            except Exception:
                log.exception("learning the confirmed trajectory failed")

    # ----------------------------------------------------------------------------- learning

    def learn(
        self, X: list[np.ndarray], y: list[str], learnt: Sequence[str] = ()
    ) -> MultiSDMClassifier:
        """Learn trajectories into a copy of the memory, save it, then swap it in.

        The live path never waits for it: fitting and saving run outside its lock, and only
        the swap takes it. The tracker of the trajectory under way keeps the memory it started
        with (its classes stay those of its estimates); the next trajectory's tracker uses the
        new one. Learners run one at a time, each from the latest memory. If learning or
        saving fails the memory in use is unchanged.

        Args:
            X: Trajectories, each an array of shape (n_steps_i, n_features).
            y: Task label of each (a new label adds a task).
            learnt: Ids of the taught demonstrations among them, saved in the same archive
                as the memory (:attr:`MemoryStore.learnt`): never learnt twice.

        Returns:
            The new memory (now :attr:`clf`).
        """
        with self._learn_lock:
            old = self.clf  # replaced, never changed in place: copying it needs no lock
            assert old is not None
            clf = learnt_copy(old, X, y)
            self.store.save(clf, learnt=learnt)
            self.clf = clf
        return clf

    def _demo_loop(self) -> None:
        while not self._stop.wait(1.0):
            try:
                new = self._watcher.poll()
                if new and self.clf is not None:
                    self.learn([t.x for t in new], [t.task for t in new], [t.id for t in new])
                    log.info("learnt %d taught demonstration(s)", len(new))
            except Exception:
                log.exception("learning demonstrations failed")


def _where(bus: BusConfig) -> str:
    """The endpoints (or the Zenoh file) a bus configuration joins, for log lines."""
    parts = [*bus.connect, *(f"{ep} (listening)" for ep in bus.listen)]
    if bus.zenoh_config is not None:
        parts.append(f"the endpoints of {bus.zenoh_config}")
    return ", ".join(parts) or "the bus (no endpoint given)"
