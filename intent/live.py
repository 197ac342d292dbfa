"""The live intention without a bus: trajectories cut from the arm's states, and the offer.

:class:`Segmenter` cuts the state stream into trajectories (a new one, with a new id, when the
arm is back home at rest, or on a ``reset`` request) and tracks the current one.
:class:`LiveIntent` adds the accept/cancel/status/reset/learn state machine around a completion
runner, with one rule for "is offered" (:func:`offer_of`) and one for "the task named"
(:func:`leading_task`). Both are plain classes; :mod:`telesdm.intent.service` is the Zenoh
adapter around them.
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from telesdm.intent.arm import check_memory, features_of_state
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.tracker import Estimate, IntentTracker
from telesdm.protocol import ArmState, AssistRequest

__all__ = [
    "LEAD_MARGIN",
    "MAX_TRAJECTORY_SAMPLES",
    "LiveIntent",
    "Reply",
    "Runner",
    "Segmenter",
    "Snapshot",
    "leading_task",
    "offer_of",
]

log = logging.getLogger(__name__)

MAX_TRAJECTORY_SAMPLES = 60_000
"""The longest trajectory kept (10 minutes of states at the server's default 100 Hz): past it
a new trajectory starts from where the arm is, so an arm that never comes home stays bounded."""

AT_REST_RAD_S = 0.02
"""The arm is at rest when no joint moves faster than this, rad/s."""

LEAD_MARGIN = 0.01
"""A task leads when its probability exceeds every other task's by at least this."""

MAX_LABEL_CHARS = 64
"""The longest task name a ``learn`` request may give."""

STALE_AFTER_RESET_S = 5.0
"""After a ``reset``, states stamped before the request (a service that lags behind the state
stream still has them queued) are not part of the new trajectory -- if stamped at most this
long before it (beyond, the clocks of the two machines disagree: the states are taken)."""


def leading_task(est: Estimate, classes: Sequence[str]) -> str:
    """The one rule for "the current best task": the most probable task of ``est`` if it
    leads the next by :data:`LEAD_MARGIN`, else ``""`` (no task leads, e.g. all equal at the
    start of a trajectory). The service publishes it as the estimate's ``label``, so the
    viewer, ``telesdm watch`` and the query API name the same task.

    Example:
        >>> import numpy as np
        >>> from types import SimpleNamespace
        >>> leading_task(SimpleNamespace(proba=np.full(3, 1 / 3)), ["a", "b", "c"])
        ''
        >>> leading_task(SimpleNamespace(proba=np.array([0.2, 0.5, 0.3])), ["a", "b", "c"])
        'b'
    """
    proba = np.asarray(est.proba, dtype=float)
    if len(proba) == 0:
        return ""
    if len(proba) == 1:
        return str(classes[0])
    first, second = np.sort(proba)[::-1][:2]
    return str(classes[int(np.argmax(proba))]) if first - second >= LEAD_MARGIN else ""


def offer_of(est: Estimate, completed: bool, assisting: bool, left_home: bool = True) -> str | None:
    """The one rule for "is offered": the task of ``est`` if it is decided on a known task,
    the motion is under way (``left_home``: an arm still at its start pose has nothing the
    memory could complete, and its remembered motion would stop there), no completion runs
    (``assisting``) and none has ended since the trajectory began (``completed``); otherwise
    ``None``."""
    if est.decided and not est.unknown and left_home and not completed and not assisting:
        return est.label
    return None


class Runner(Protocol):
    """What :class:`LiveIntent` needs of the completion runner
    (:class:`~telesdm.intent.assist.completion.CompletionRunner`)."""

    @property
    def busy(self) -> bool:
        """Whether a completion is claimed or running."""
        ...

    @property
    def task(self) -> str:
        """The task of the current (or last) run."""
        ...

    def claim(self, task: str) -> bool:
        """Claim the runner for ``task``; ``False`` if it is busy."""
        ...

    def cancel(self, reason: str) -> bool:
        """Ask the running completion to stop; ``False`` if none runs."""
        ...

    def observe(self, st: ArmState) -> bool:
        """Check one state during a run (the task's touch)."""
        ...


@dataclass(frozen=True)
class Snapshot:
    """The current estimate, as the service publishes it.

    Attributes:
        estimate: The tracker's latest estimate.
        classes: The tasks of its columns (the current trajectory's memory's).
        offer: Whether its task is offered (:func:`offer_of`).
        label: The task it names (:func:`leading_task`; the offered one when ``offer``).
        trajectory: The id of the trajectory it is about (:attr:`Segmenter.trajectory_id`).
    """

    estimate: Estimate
    classes: list[str]
    offer: bool
    label: str = ""
    trajectory: str = ""


@dataclass(frozen=True)
class Reply:
    """The answer to an :class:`~telesdm.protocol.AssistRequest` (an ``AssistReply`` without
    its header).

    Attributes:
        state: ``offered``, ``idle``, ``running``, ``cancelled`` or ``failed``.
        task: The task it is about (``""``: none).
        success: Always ``False`` here (only a run's end reports success).
        detail: Why, for refusals.
        client: Who accepted the run (``status`` of a running one, and an accept's own reply).
        claimed: This accept claimed the runner: start the run and publish this reply.
        learn: A ``learn`` request's trajectory, shape (n_steps, n_features): the caller learns
            it as ``task`` (``None`` for every other reply).
    """

    state: str
    task: str = ""
    success: bool = False
    detail: str = ""
    client: str = ""
    claimed: bool = False
    learn: np.ndarray | None = field(default=None, compare=False, repr=False)


class Segmenter:
    """Cuts the arm's states into trajectories and tracks the current one.

    A state is a sample of the trajectory once ``1 / clf.sample_hz`` of the arm's time (its
    stamps) has passed since the last sample, so that a memory that reads by time sees a live
    motion at the pace of its demonstrations whatever rate the server publishes at (a memory
    of unknown rate: every state); the home and rest checks see every state.

    A new trajectory starts when the arm, having left its home pose by more than
    ``2 * home_rad`` on some joint, is back within ``home_rad`` on every joint and at rest
    (never during a completion), or when the trajectory reaches ``max_samples``. Not locked:
    :class:`LiveIntent` serialises its calls.

    Args:
        clf: A fitted memory of :func:`~telesdm.intent.arm.arm_features` columns.
        modalities: The columns it takes from each state.
        home_rad: Home radius, rad (largest per-joint deviation from the home pose).
        max_samples: The longest trajectory kept.
        id_prefix: What every trajectory id starts with (default: 8 random hex digits, so
            that ids stay unique across restarts of the service).

    Attributes:
        clf: The memory the next trajectory's tracker uses.
        trajectory_id: The current trajectory's id, ``<id_prefix>-<n>`` with ``n`` counting
            the trajectories from 1: a new one with every new trajectory.
        q_home: The home pose, shape (n_joints,), rad; the first state's until :meth:`set_home`.
        estimate: The current trajectory's latest estimate.
        completed: A completion ended during this trajectory (no offer until the next).
        previous: The features of the trajectory before this one, shape (n_steps,
            n_features) (empty before the first ends).
    """

    def __init__(
        self,
        clf: MultiSDMClassifier,
        modalities: Sequence[str] = ("joints",),
        home_rad: float = 0.05,
        max_samples: int = MAX_TRAJECTORY_SAMPLES,
        id_prefix: str | None = None,
    ) -> None:
        check_memory(clf, modalities)
        self.clf = clf
        self._period_ns = 0
        self._taken_ns: int | None = None  # the stamp of the last state taken as a sample
        self.id_prefix = secrets.token_hex(4) if id_prefix is None else str(id_prefix)
        self._n_trajectories = 0
        self.trajectory_id = ""
        self.modalities = tuple(modalities)
        self.home_rad = float(home_rad)
        self.max_samples = int(max_samples)
        self.q_home: np.ndarray | None = None
        self._samples: list[np.ndarray] = []
        self._last: ArmState | None = None  # the last state taken
        self.previous = np.zeros((0, 0))
        self._after_ns = 0
        self.reset()

    @property
    def left_home(self) -> bool:
        """The arm has left home by more than ``2 * home_rad`` during this trajectory."""
        return self._left_home

    def reset(self, after_ns: int = 0) -> None:
        """Start a new trajectory, with a new :attr:`trajectory_id`, tracked with :attr:`clf`,
        from the next state on -- the next stamped at or after ``after_ns`` (ns, the states'
        clock) if one is given (see :data:`STALE_AFTER_RESET_S`)."""
        self._after_ns = int(after_ns)
        self._n_trajectories += 1
        self.trajectory_id = f"{self.id_prefix}-{self._n_trajectories}"
        if self._samples:
            self.previous = self.trajectory()
        self._tracker: IntentTracker = self.clf.tracker()
        self._samples = []
        self._last = None
        self._taken_ns = None
        hz = self.clf.sample_hz
        self._period_ns = round(1e9 / hz) if hz else 0
        self.estimate: Estimate = self._tracker.estimate
        self._left_home = False
        self.completed = False

    @property
    def classes(self) -> list[str]:
        """The tasks of :attr:`estimate`'s columns."""
        return [str(c) for c in self._tracker.classes]

    def trajectory(self) -> np.ndarray:
        """The features since the trajectory began, array of shape (n_steps, n_features)."""
        return np.asarray(self._samples)

    def _repeats(self, st: ArmState) -> bool:
        """``st`` is the last state again, bit for bit (same command, joints and speeds): what a
        lockstep server publishes while no command comes (no time passed for the arm). It adds
        nothing to the motion, so it is not a sample: a trajectory's length is the arm's time."""
        last = self._last
        return (
            last is not None
            and st.cmd_seq == last.cmd_seq
            and np.array_equal(st.q, last.q)
            and np.array_equal(st.dq, last.dq)
        )

    def push(self, st: ArmState, assisting: bool = False) -> Estimate:
        """Take one state (a new trajectory first if it ends the current one).

        Args:
            st: The state.
            assisting: A completion is running: the trajectory goes on whatever the arm does.

        Returns:
            The estimate after it.
        """
        if 0 < self._after_ns - st.stamp_ns < STALE_AFTER_RESET_S * 1e9:
            return self.estimate  # queued before the reset: the old trajectory's
        self._after_ns = 0
        if self._repeats(st):
            return self.estimate  # a lockstep server's heartbeat: no time passed for the arm
        self._last = st
        q = np.asarray(st.q, dtype=float)
        if self.q_home is None:
            self.q_home = q.copy()
        d_home = float(np.max(np.abs(q - self.q_home)))
        at_rest = float(np.max(np.abs(st.dq))) < AT_REST_RAD_S
        if self._left_home and d_home < self.home_rad and at_rest and not assisting:
            self.reset()
        elif len(self._samples) >= self.max_samples and not assisting:
            log.info(
                "the arm has not come back home for %d states: starting a new trajectory",
                len(self._samples),
            )
            self.reset()
        if d_home > 2 * self.home_rad:
            self._left_home = True
        if self._taken_ns is not None and 0 <= st.stamp_ns - self._taken_ns < self._period_ns:
            return self.estimate  # between two samples at the memory's rate
        self._taken_ns = st.stamp_ns
        x = features_of_state(st, self.modalities)
        self._samples.append(x)
        self.estimate = self._tracker.update(x)
        return self.estimate


class LiveIntent:
    """The live path of the intention service: states in, estimates and replies out.

    Thread-safe: states, requests, snapshots and a memory swap may come from different
    threads; one lock covers the trajectory, the estimate and the offer, so an ``accept``
    checks the offer and claims the runner at once.

    Args:
        clf: A fitted memory (see :class:`Segmenter`).
        runner: Runs an accepted completion (:class:`Runner`).
        modalities, home_rad, max_samples, id_prefix: As :class:`Segmenter`.
    """

    def __init__(
        self,
        clf: MultiSDMClassifier,
        runner: Runner,
        *,
        modalities: Sequence[str] = ("joints",),
        home_rad: float = 0.05,
        max_samples: int = MAX_TRAJECTORY_SAMPLES,
        id_prefix: str | None = None,
    ) -> None:
        self._runner = runner
        self._lock = threading.RLock()
        self._seg = Segmenter(clf, modalities, home_rad, max_samples, id_prefix)
        self._accepted_by = ""  # the client whose accept started the current (or last) run

    @property
    def clf(self) -> MultiSDMClassifier:
        """The memory in use (the next trajectory's)."""
        return self._seg.clf

    @property
    def accepted_by(self) -> str:
        """The client whose accept started the current (or last) run."""
        return self._accepted_by

    @property
    def q_home(self) -> np.ndarray | None:
        """The home pose, shape (n_joints,), rad, or ``None`` before a state or :meth:`set_home`."""
        with self._lock:
            return self._seg.q_home

    def use(self, clf: MultiSDMClassifier) -> None:
        """Swap in a new memory: the trajectory under way keeps its tracker, the next uses it."""
        check_memory(clf, self._seg.modalities)
        with self._lock:
            self._seg.clf = clf

    def set_home(self, q_home: np.ndarray) -> None:
        """The home pose from the server, shape (n_joints,), rad."""
        with self._lock:
            self._seg.q_home = np.asarray(q_home, dtype=float)

    def observe(self, st: ArmState) -> Estimate:
        """Take one state of the arm; the estimate after it."""
        assisting = self._runner.busy
        if assisting:
            self._runner.observe(st)
        with self._lock:
            return self._seg.push(st, assisting)

    def trajectory(self) -> np.ndarray:
        """The features observed since the trajectory began, shape (n_steps, n_features)."""
        with self._lock:
            return self._seg.trajectory()

    def completion_ended(self) -> None:
        """A completion that streamed has ended: no new offer before the arm is home again."""
        with self._lock:
            self._seg.completed = True

    def offered(self) -> str | None:
        """The task offered now, or ``None`` (:func:`offer_of` of the current estimate)."""
        with self._lock:
            seg = self._seg
            return offer_of(seg.estimate, seg.completed, self._runner.busy, seg.left_home)

    def snapshot(self) -> Snapshot:
        """The current estimate, whether it is offered and the task it names."""
        with self._lock:
            est, classes = self._seg.estimate, self._seg.classes
            offer = self.offered()
            label = offer if offer is not None else leading_task(est, classes)
            return Snapshot(est, classes, offer is not None, label, self._seg.trajectory_id)

    def request(self, req: AssistRequest) -> Reply:
        """Answer an ``accept``, ``cancel``, ``status``, ``reset`` or ``learn`` request.

        A reply with ``claimed`` set means the runner is now claimed for its task: the caller
        starts the run and publishes the reply; one with ``learn`` set carries the trajectory
        the caller learns as ``task``. ``reset`` starts a new trajectory where the arm is (a
        new attempt). Every other reply changes nothing.
        """
        if req.action == "cancel":
            return self._cancel(req.client)
        if req.action == "status":
            return self._status()
        if req.action == "accept":
            return self._accept(req.client, req.task)
        if req.action == "reset":
            return self._reset(req.client, req.stamp_ns)
        if req.action == "learn":
            return self._learn(req.task)
        return Reply("failed", detail=f"unknown action {req.action!r}")

    def _reset(self, client: str, stamp_ns: int) -> Reply:
        with self._lock:
            if self._runner.busy:
                return Reply("failed", self._runner.task, detail="a completion runs: cancel it")
            self._seg.reset(after_ns=stamp_ns)
        log.info("new attempt (asked by %s): the estimate starts again where the arm is", client)
        return Reply("idle", detail="new attempt: the estimate starts again here")

    def _learn(self, task: str) -> Reply:
        """The trajectory to learn as ``task``: the current one once the arm has left home,
        else the one before it (the arm came home since)."""
        task = task.strip()
        if not task or len(task) > MAX_LABEL_CHARS:
            why = "a learn request needs a task name" if not task else "the name is too long"
            return Reply("failed", task[:MAX_LABEL_CHARS], detail=f"{why} (1-{MAX_LABEL_CHARS})")
        with self._lock:
            if self._runner.busy:
                return Reply("failed", task, detail="a completion runs")
            seg = self._seg
            x = seg.trajectory() if seg.left_home or not len(seg.previous) else seg.previous
        if len(x) < 2:
            return Reply("failed", task, detail="no trajectory to learn yet")
        known = task in {str(c) for c in self.clf.classes_}
        what = "more of" if known else "a new task,"
        return Reply("idle", task, detail=f"learning {what} {task!r} ({len(x)} states)", learn=x)

    def _cancel(self, client: str) -> Reply:
        reason = "cancelled by " + client
        if self._runner.cancel(reason):
            # Published as ``cancelled`` once the lease is given back (the run's end).
            return Reply("cancelled", self._runner.task, detail=reason)
        return Reply("idle", detail="nothing to cancel")

    def _status(self) -> Reply:
        with self._lock:
            if self._runner.busy:
                return Reply("running", self._runner.task, client=self._accepted_by)
            label = self.offered()
            return Reply("offered", label) if label is not None else Reply("idle")

    def _accept(self, client: str, task: str) -> Reply:
        with self._lock:  # check and claim at once: two tabs may accept together
            if self._runner.busy:
                return Reply("running", self._runner.task, detail="already running")
            label = self.offered()
            if label is None:
                return Reply("failed", detail="nothing is offered")
            if task and task != label:
                return Reply("failed", task, detail=f"the offer is {label!r}")
            if not self._runner.claim(label):
                return Reply("running", self._runner.task, detail="already running")
            self._accepted_by = client
        return Reply("running", label, detail="taking the lease", client=client, claimed=True)
