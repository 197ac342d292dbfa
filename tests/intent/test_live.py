"""The live intention without Zenoh: segmentation and the accept/cancel/status/reset/learn machine.

States are real :class:`~telesdm.protocol.ArmState` messages of synthetic joint trajectories,
requests real :class:`~telesdm.protocol.AssistRequest` messages, the memory the shared
``synthetic_classifier`` and the runner the real
:class:`~telesdm.intent.assist.completion.CompletionRunner` (claimed, never started: starting
it needs a robot link).
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
import pytest

from telesdm.errors import ConfigError
from telesdm.experiments.synthetic import HOME, make_tasks
from telesdm.intent.assist.completion import CompletionRunner
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.learning import learnt_copy
from telesdm.intent.live import LiveIntent, Reply, Segmenter, leading_task, offer_of
from telesdm.intent.tracker import REASONS
from telesdm.protocol import ArmState, AssistRequest

RATE_HZ = 50.0  # the synthetic trajectories' sampling rate
HOME_RAD = 0.05


def _state(q: np.ndarray, dq: np.ndarray | None = None, seq: int = 0) -> ArmState:
    z3, z6 = np.zeros(3), np.zeros(6)
    return ArmState(
        robot="pa10",
        seq=seq,
        stamp_ns=0,
        q=np.asarray(q, dtype=float),
        dq=z6 if dq is None else np.asarray(dq, dtype=float),
        tau=z6,
        q_cmd=np.asarray(q, dtype=float),
        tool_pos=z3,
        tool_quat=np.array([1.0, 0.0, 0.0, 0.0]),
        force=z3,
    )


def _states(traj: np.ndarray) -> Iterator[ArmState]:
    """One state per row, with the velocities of the motion (rad/s)."""
    dq = np.gradient(traj, axis=0) * RATE_HZ
    for i, (q, v) in enumerate(zip(traj, dq, strict=True)):
        yield _state(q, v, seq=i)


def _runner() -> CompletionRunner:
    return CompletionRunner(
        IntentConfig(),
        link=None,  # never started here
        trajectory=lambda: np.zeros((0, 6)),
        report=lambda *a: None,
        on_end=lambda *a: None,
        stop=threading.Event(),
    )


def _request(action: str, client: str = "op", task: str = "") -> AssistRequest:
    return AssistRequest(robot="pa10", seq=1, stamp_ns=0, client=client, action=action, task=task)


@pytest.fixture(scope="module")
def unseen() -> tuple[np.ndarray, str]:
    """A trajectory of ``task_0`` that the memory has not learnt (it is decided at 41/139)."""
    X, y = make_tasks(1, 5, 6, seed=11)
    return X[0], str(y[0])


@dataclass
class Offering:
    """A live intention that has just offered ``task`` after ``n`` states of ``traj``."""

    live: LiveIntent
    runner: CompletionRunner
    traj: np.ndarray
    task: str
    n: int


@pytest.fixture
def offering(synthetic_classifier: MultiSDMClassifier, unseen: tuple[np.ndarray, str]) -> Offering:
    traj, task = unseen
    runner = _runner()
    live = LiveIntent(synthetic_classifier, runner, home_rad=HOME_RAD)
    n = _drive_until_offered(live, traj)
    assert live.offered() == task
    return Offering(live, runner, traj, task, n)


def _drive_until_offered(live: LiveIntent, traj: np.ndarray) -> int:
    """Feed states until the offer; how many were fed."""
    for i, st in enumerate(_states(traj)):
        live.observe(st)
        if live.offered() is not None:
            return i + 1
    raise AssertionError(f"never offered: {live.snapshot().estimate}")


def _go_home(live: LiveIntent, q_from: np.ndarray, n: int = 40) -> None:
    """Move back home in ``n`` states, then stay there at rest."""
    path = q_from + np.linspace(0.0, 1.0, n)[:, None] * (HOME - q_from)
    for st in _states(path):
        live.observe(st)
    live.observe(_state(HOME))


# --------------------------------------------------------------------------------- the offer


@pytest.mark.parametrize(
    ("decided", "unknown", "completed", "assisting", "left_home", "offered"),
    [
        (True, False, False, False, True, True),
        (False, False, False, False, True, False),
        (True, True, False, False, True, False),
        (True, False, True, False, True, False),
        (True, False, False, True, True, False),
        (True, False, False, False, False, False),
    ],
)
def test_offer_only_when_decided_known_under_way_not_completed_not_assisting(
    synthetic_classifier: MultiSDMClassifier,
    decided: bool,
    unknown: bool,
    completed: bool,
    assisting: bool,
    left_home: bool,
    offered: bool,
) -> None:
    est = replace(synthetic_classifier.tracker().estimate, decided=decided, unknown=unknown)
    got = offer_of(est, completed=completed, assisting=assisting, left_home=left_home)
    assert got == (est.label if offered else None)


def test_a_decided_trajectory_is_offered_and_the_snapshot_says_so(
    synthetic_classifier: MultiSDMClassifier, unseen: tuple[np.ndarray, str]
) -> None:
    traj, task = unseen
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD)
    first = live.snapshot()
    assert not first.offer and not first.estimate.decided
    assert first.classes == list(synthetic_classifier.classes_)
    n = _drive_until_offered(live, traj)
    assert n < len(traj)
    snap = live.snapshot()
    assert snap.offer and snap.estimate.decided and snap.estimate.label == task
    assert live.request(_request("status")) == Reply("offered", task)


def test_nothing_is_offered_before_a_decision(synthetic_classifier: MultiSDMClassifier) -> None:
    live = LiveIntent(synthetic_classifier, _runner())
    live.observe(_state(HOME))
    assert live.request(_request("status")) == Reply("idle")
    rep = live.request(_request("accept"))
    assert (rep.state, rep.detail, rep.claimed) == ("failed", "nothing is offered", False)


# ---------------------------------------------------------------------- accept, cancel, status


def test_two_accepts_at_once_one_wins(offering: Offering) -> None:
    live, runner, task = offering.live, offering.runner, offering.task
    start = threading.Barrier(2)
    replies: dict[str, Reply] = {}

    def accept(client: str) -> None:
        start.wait()
        replies[client] = live.request(_request("accept", client, task))

    threads = [threading.Thread(target=accept, args=(c,)) for c in ("tab-1", "tab-2")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10.0)
    winners = [c for c, r in replies.items() if r.claimed]
    assert len(winners) == 1, replies
    (winner,) = winners
    (loser,) = set(replies) - {winner}
    assert replies[winner] == Reply(
        "running", task, detail="taking the lease", client=winner, claimed=True
    )
    assert replies[loser] == Reply("running", task, detail="already running")
    assert runner.busy and runner.task == task and live.accepted_by == winner
    assert live.offered() is None and not live.snapshot().offer  # running: no offer
    # A late joiner asking for the state learns who accepted the run.
    assert live.request(_request("status", "late-tab")) == Reply("running", task, client=winner)


def test_accepting_another_task_fails_naming_the_offer(offering: Offering) -> None:
    live, runner, task = offering.live, offering.runner, offering.task
    rep = live.request(_request("accept", task="task_4"))
    assert (rep.state, rep.task, rep.claimed) == ("failed", "task_4", False)
    assert rep.detail == f"the offer is {task!r}"
    assert not runner.busy and live.offered() == task  # still offered
    assert live.request(_request("accept", task="")).claimed  # "" accepts whatever is offered


def test_cancel(offering: Offering) -> None:
    live, task = offering.live, offering.task
    assert live.request(_request("cancel")) == Reply("idle", detail="nothing to cancel")
    assert live.request(_request("accept", "op")).claimed
    rep = live.request(_request("cancel", "teleop-7"))
    assert rep == Reply("cancelled", task, detail="cancelled by teleop-7")


def test_an_unknown_action_fails_naming_it(synthetic_classifier: MultiSDMClassifier) -> None:
    live = LiveIntent(synthetic_classifier, _runner())
    assert live.request(_request("pause")) == Reply("failed", detail="unknown action 'pause'")


def test_no_offer_after_a_completion_until_the_arm_is_home(offering: Offering) -> None:
    live, traj, task, n = offering.live, offering.traj, offering.task, offering.n
    live.completion_ended()  # what the runner's end does
    for st in _states(traj[n:]):  # the rest of the task: still decided, never offered again
        live.observe(st)
        assert live.offered() is None and not live.snapshot().offer
    assert live.snapshot().estimate.decided
    assert live.request(_request("status")) == Reply("idle")
    assert live.request(_request("accept")).detail == "nothing is offered"
    _go_home(live, traj[-1])
    assert len(live.trajectory()) == 1  # a new trajectory, started at home
    _drive_until_offered(live, traj)  # offered again
    assert live.offered() == task


# ------------------------------------------------------------------------------- segmentation


def test_a_new_trajectory_starts_back_home_at_rest_after_leaving(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    seg = Segmenter(synthetic_classifier, home_rad=HOME_RAD)
    seg.push(_state(HOME))
    assert np.array_equal(seg.q_home, HOME)  # the first state, until the server's info
    near = HOME + 1.5 * HOME_RAD  # left home, but not by more than twice the radius
    for q in (near, HOME):
        seg.push(_state(q))
    assert len(seg.trajectory()) == 3  # not a new trajectory: it never really left
    away = HOME + 2.5 * HOME_RAD
    seg.push(_state(away))
    seg.push(_state(HOME + 0.5 * HOME_RAD, dq=np.full(6, 0.1)))  # back, but moving
    assert len(seg.trajectory()) == 5
    seg.push(_state(HOME + 0.5 * HOME_RAD))  # back within the radius, at rest
    assert len(seg.trajectory()) == 1
    np.testing.assert_array_equal(seg.trajectory()[0], HOME + 0.5 * HOME_RAD)


def test_no_new_trajectory_while_a_completion_runs(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    seg = Segmenter(synthetic_classifier, home_rad=HOME_RAD, max_samples=3)
    for q in (HOME, HOME + 1.0, HOME + 0.9, HOME):
        seg.push(_state(q), assisting=True)
    assert len(seg.trajectory()) == 4  # neither home nor the bound cut a completion


def test_a_lockstep_heartbeat_is_not_a_sample(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    """A lockstep server republishes the last state while no command comes: the arm's time
    did not pass, so the trajectory does not grow (a pause of the script is not a pause of the
    motion); the next command's state is taken."""
    seg = Segmenter(synthetic_classifier, home_rad=HOME_RAD)
    moving = np.full(6, 0.1)
    seg.push(_state(HOME + 0.2, moving, seq=0))
    for seq in range(1, 6):
        seg.push(_state(HOME + 0.2, moving, seq=seq))  # the same state under a new header
    assert len(seg.trajectory()) == 1
    seg.push(_state(HOME + 0.21, moving, seq=6))
    assert len(seg.trajectory()) == 2


def test_the_server_home_pose_is_used_for_the_home_rule(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD)
    home = HOME + 0.3
    live.set_home(home)
    for q in (HOME, home + 1.0, home):  # the first state is not home: the server's pose is
        live.observe(_state(q))
    assert len(live.trajectory()) == 1
    np.testing.assert_array_equal(live.q_home, home)


def test_a_trajectory_that_never_comes_home_is_bounded(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    live = LiveIntent(synthetic_classifier, _runner(), max_samples=50)
    away = np.full(6, 1.0)  # far from home, moving: never a new trajectory by the home rule
    for i in range(400):
        live.observe(_state(away + 1e-3 * i, dq=np.full(6, 0.1)))
        assert len(live.trajectory()) <= 50
    assert len(live.trajectory()) == 50  # a new one every 50 states: 400 ends a full one
    assert live.q_home is not None  # the first state, taken under the lock


def test_every_new_trajectory_has_a_new_id(synthetic_classifier: MultiSDMClassifier) -> None:
    """Back home at rest, a ``reset`` and the length bound each start a trajectory with a new
    id; a heartbeat does not. Without a given prefix each segmenter (each run of the service)
    draws its own, so ids do not repeat across restarts."""
    seg = Segmenter(synthetic_classifier, home_rad=HOME_RAD, max_samples=5, id_prefix="svc")
    assert seg.trajectory_id == "svc-1"
    seg.push(_state(HOME))
    seg.push(_state(HOME + 2.5 * HOME_RAD, seq=1))
    seg.push(_state(HOME + 2.5 * HOME_RAD, seq=1))  # a heartbeat: not a sample, the same id
    assert seg.trajectory_id == "svc-1" and len(seg.trajectory()) == 2
    seg.push(_state(HOME, seq=2))  # home at rest after leaving it
    assert seg.trajectory_id == "svc-2" and len(seg.trajectory()) == 1
    seg.reset()  # a new attempt
    assert seg.trajectory_id == "svc-3"
    away = np.full(6, 1.0)
    for i in range(6):  # never home: the sixth state ends the bound of 5
        seg.push(_state(away + 1e-3 * i, dq=np.full(6, 0.1), seq=3 + i))
    assert seg.trajectory_id == "svc-4" and len(seg.trajectory()) == 1
    prefixes = {Segmenter(synthetic_classifier).id_prefix for _ in range(20)}
    assert len(prefixes) == 20 and all(len(p) == 8 for p in prefixes)


def test_the_snapshot_says_its_trajectory_keyframes_and_why_not_decided(
    synthetic_classifier: MultiSDMClassifier, unseen: tuple[np.ndarray, str]
) -> None:
    traj, task = unseen
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD, id_prefix="t")
    first = live.snapshot()
    assert (first.trajectory, first.estimate.n_keyframes) == ("t-1", 0)
    assert first.estimate.reason == "threshold"  # all tasks equally likely
    keyframes, reasons = [], []
    for st in _states(traj):
        live.observe(st)
        snap = live.snapshot()
        est = snap.estimate
        assert snap.trajectory == "t-1"
        assert est.reason in REASONS and (est.reason == "") == est.decided, est
        keyframes.append(est.n_keyframes)
        reasons.append(est.reason)
    assert keyframes == sorted(keyframes) and keyframes[-1] > keyframes[0] >= 0
    assert "threshold" in reasons and "" in reasons  # undecided at first, decided on task
    assert live.snapshot().estimate.label == task
    assert live.request(_request("reset")).state == "idle"
    after = live.snapshot()
    assert (after.trajectory, after.estimate.n_keyframes) == ("t-2", 0)
    assert after.estimate.reason == "threshold" and not after.estimate.decided


# ---------------------------------------------------------------------------------- memories


def test_a_new_memory_is_used_from_the_next_trajectory(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    X, _ = make_tasks(2, 6, 6, seed=3)
    bigger = learnt_copy(synthetic_classifier, X[-2:], ["task_5", "task_5"])
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD)
    live.set_home(HOME)
    live.observe(_state(HOME + 1.0))
    live.use(bigger)
    assert live.clf is bigger
    live.observe(_state(HOME + 1.0))
    assert len(live.snapshot().classes) == 5  # the trajectory under way keeps its memory
    live.observe(_state(HOME))  # home at rest: a new trajectory, with the new memory
    assert live.snapshot().classes == [*synthetic_classifier.classes_, "task_5"]
    assert len(live.snapshot().estimate.proba) == 6


def test_a_memory_of_another_width_is_refused(synthetic_classifier: MultiSDMClassifier) -> None:
    with pytest.raises(ConfigError, match="expects 6 features, these give 13"):
        Segmenter(synthetic_classifier, modalities=("joints", "tool_pose"))


# ------------------------------------------------------------------- the task named, new attempts


def test_no_task_is_named_while_all_are_equally_likely(
    synthetic_classifier: MultiSDMClassifier, unseen: tuple[np.ndarray, str]
) -> None:
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD)
    snap = live.snapshot()
    assert np.allclose(snap.estimate.proba, 1 / 5) and snap.label == ""  # not classes[0]
    traj, task = unseen
    _drive_until_offered(live, traj)
    snap = live.snapshot()
    assert snap.label == task == leading_task(snap.estimate, snap.classes)


@pytest.mark.parametrize(
    ("proba", "label"),
    [([0.2] * 5, ""), ([0.205, 0.2, 0.2, 0.2, 0.195], ""), ([0.1, 0.6, 0.1, 0.1, 0.1], "b")],
)
def test_a_task_is_named_when_it_leads_the_next_by_the_margin(
    synthetic_classifier: MultiSDMClassifier, proba: list[float], label: str
) -> None:
    est = replace(synthetic_classifier.tracker().estimate, proba=np.asarray(proba))
    assert leading_task(est, ["a", "b", "c", "d", "e"]) == label


def test_a_new_attempt_starts_where_the_arm_is_and_may_be_offered_again(
    offering: Offering,
) -> None:
    live, traj, task, n = offering.live, offering.traj, offering.task, offering.n
    live.completion_ended()  # a completion ended: no offer until home, or a new attempt
    assert live.offered() is None
    rep = live.request(_request("reset", "viewer-1"))
    assert rep == Reply("idle", detail="new attempt: the estimate starts again here")
    assert len(live.trajectory()) == 0 and live.snapshot().label == ""
    live.observe(_state(traj[n]))
    assert len(live.trajectory()) == 1  # the new trajectory starts where the arm is
    _drive_until_offered(live, traj)  # away from home, and offered again
    assert live.offered() == task


def test_no_new_attempt_while_a_completion_runs(offering: Offering) -> None:
    live, task = offering.live, offering.task
    assert live.request(_request("accept", "op")).claimed
    n = len(live.trajectory())
    rep = live.request(_request("reset"))
    assert (rep.state, rep.task, rep.detail) == ("failed", task, "a completion runs: cancel it")
    assert len(live.trajectory()) == n


def test_learn_names_the_current_trajectory_or_the_one_before(
    synthetic_classifier: MultiSDMClassifier, unseen: tuple[np.ndarray, str]
) -> None:
    traj, _ = unseen
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD)
    live.set_home(HOME)
    assert live.request(_request("learn", task="  ")).state == "failed"
    rep = live.request(_request("learn", task="wave"))
    assert (rep.state, rep.detail, rep.learn) == ("failed", "no trajectory to learn yet", None)
    for st in _states(traj):
        live.observe(st)
    rep = live.request(_request("learn", task=" wave "))
    assert rep.state == "idle" and rep.task == "wave" and rep.learn is not None
    assert rep.detail == f"learning a new task, 'wave' ({len(traj)} states)"
    np.testing.assert_array_equal(rep.learn, traj)
    _go_home(live, traj[-1])  # home: a new trajectory, which has not left home yet
    again = live.request(_request("learn", task="task_1"))
    assert again.detail.startswith("learning more of 'task_1'")
    assert again.learn is not None and len(again.learn) == len(traj) + 40  # the one before


def test_states_queued_before_a_reset_stay_out_of_the_new_trajectory(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    """A service that lags behind the state stream still has older states queued when the
    reset arrives: those stamped before the request (up to 5 s: beyond, the machines' clocks
    disagree) are not the new attempt's."""
    live = LiveIntent(synthetic_classifier, _runner(), home_rad=HOME_RAD)
    t = 1_000_000_000_000
    req = replace(_request("reset"), stamp_ns=t)
    live.observe(replace(_state(HOME + 1.0), stamp_ns=t - 2_000_000_000))
    assert live.request(req).state == "idle"
    live.observe(replace(_state(HOME + 1.0), stamp_ns=t - 1_000_000_000))  # queued: skipped
    assert len(live.trajectory()) == 0
    live.observe(replace(_state(HOME + 1.0), stamp_ns=t + 1))
    assert len(live.trajectory()) == 1
    live.request(req)
    live.observe(replace(_state(HOME + 1.0), stamp_ns=t - 6_000_000_000))  # another clock
    assert len(live.trajectory()) == 1


def test_states_are_sampled_at_the_memorys_rate_whatever_rate_they_come_at(
    synthetic_classifier: MultiSDMClassifier,
) -> None:
    """States every 2 ms (500 Hz) into a segmenter of a memory sampled at 50 Hz give the
    trajectory and the estimate of that motion fed at 50 Hz; a memory of unknown rate takes
    every state."""
    X, _ = make_tasks(1, 5, 6, seed=3)
    x = X[0]
    fine = np.repeat(x, 10, axis=0)  # each 50 Hz sample held for 10 states of 2 ms
    states = [
        replace(st, stamp_ns=2_000_000 * i, q_cmd=st.q, cmd_seq=i)
        for i, st in enumerate(_states(fine))
    ]
    at_rate = copy.copy(synthetic_classifier)
    at_rate.sample_hz = RATE_HZ
    seg = Segmenter(at_rate, home_rad=HOME_RAD)
    for st in states:
        est = seg.push(st)
    np.testing.assert_array_equal(seg.trajectory(), x)
    ref = Segmenter(synthetic_classifier, home_rad=HOME_RAD)
    for st in _states(x):
        ref_est = ref.push(st)
    np.testing.assert_allclose(est.proba, ref_est.proba)
    every = Segmenter(synthetic_classifier, home_rad=HOME_RAD)
    for st in states:
        every.push(st)
    assert len(every.trajectory()) == len(fine)
