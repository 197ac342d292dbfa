"""The lease take-over policy as a plain state machine: no Zenoh, no server, a made-up clock."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.client.devices.base import BUTTON_ENABLE, StylusSample
from telesdm.client.takeover import Action, Decision, TakeoverPolicy

ME, OTHER, ASSIST = "op-1", "op-2", "intent-1"
NOTHING, ACQUIRE, CANCEL = Action.NOTHING, Action.ACQUIRE, Action.CANCEL_AND_ACQUIRE


def at(x_m: float, enabled: bool = True) -> StylusSample:
    """A stylus sample ``x_m`` metres along x, enable held or not."""
    return StylusSample(
        t=0.0,
        pos=np.array([x_m, 0.0, 0.0]),
        quat=np.array([1.0, 0.0, 0.0, 0.0]),
        buttons=BUTTON_ENABLE if enabled else 0,
    )


def policy(**kw: float) -> TakeoverPolicy:
    return TakeoverPolicy(
        ME, takeover_m=kw.get("takeover_m", 0.01), retry_s=kw.get("retry_s", 0.25)
    )


def assistance_of_mine(p: TakeoverPolicy) -> None:
    """This operator drove, then gave the lease to the assistance, now seen in mode assist."""
    p.observe(ME, "teleop")
    p.drove()
    p.observe(ASSIST, "assist")


def test_a_free_lease_is_taken_when_the_stylus_moves_with_enable_held() -> None:
    p = policy()
    assert p.decide(at(0.0), "", now=0.0).action is NOTHING  # where the stylus is
    assert p.decide(at(0.009), "", now=0.1).action is NOTHING  # 9 mm < takeover_m
    assert p.decide(at(0.02, enabled=False), "", now=0.2).action is NOTHING  # no deadman
    assert p.decide(at(0.011), "", now=0.3) == Decision(ACQUIRE)
    assert p.granted() is False  # a free lease: no take-back from the assistance


def test_before_any_state_nothing_is_done() -> None:
    p = policy()
    for k in range(5):
        assert p.decide(at(0.05 * k), None, now=float(k)).action is NOTHING


def test_our_assistance_is_cancelled_on_the_motion_gesture() -> None:
    p = policy()
    assistance_of_mine(p)
    # The first sample under the assistance is the reference, however far the stylus is.
    assert p.decide(at(0.5), ASSIST, now=0.0).action is NOTHING
    assert p.decide(at(0.505), ASSIST, now=0.1).action is NOTHING  # 5 mm
    assert p.decide(at(0.52, enabled=False), ASSIST, now=0.2).action is NOTHING
    assert p.decide(at(0.52), ASSIST, now=0.3) == Decision(CANCEL)
    assert p.granted() is True  # control taken back
    # Having driven again, the next assistance is ours too, with a fresh reference.
    p.observe(ME, "teleop")
    p.observe(ASSIST, "assist")
    assert p.decide(at(0.52), ASSIST, now=1.0).action is NOTHING
    assert p.decide(at(0.52), ASSIST, now=1.1).action is NOTHING


def test_an_operator_lease_is_never_taken() -> None:
    p = policy()
    p.observe(OTHER, "teleop")  # another operator drives (not the assistance)
    for k in range(10):
        assert p.decide(at(0.02 * k), OTHER, now=0.3 * k).action is NOTHING


def test_another_operators_assistance_is_left_alone() -> None:
    p = policy()
    p.observe(OTHER, "teleop")  # the other operator drove last, then accepted
    p.observe(ASSIST, "assist")
    for k in range(10):  # this operator moves 18 cm, presses and releases
        d = p.decide(at(0.02 * k, enabled=k % 2 == 0), ASSIST, now=0.3 * k)
        assert d.action is NOTHING, (k, d)


def test_a_state_of_our_own_id_without_the_lease_is_not_an_assistance() -> None:
    p = policy()
    p.drove()
    p.observe(ME, "assist")  # a stale state: we released, the state says we hold it
    for k in range(4):
        assert p.decide(at(0.05 * k), ME, now=float(k)).action is NOTHING


def test_the_press_gesture_needs_a_fresh_press() -> None:
    p = policy()
    assistance_of_mine(p)
    assert p.decide(at(0.0), ASSIST, now=0.0).action is NOTHING  # enable held through it
    for k in range(1, 5):  # held and moved 20 cm: a drifting hand, not a request
        assert p.decide(at(0.05 * k), ASSIST, now=0.3 * k, gesture="press").action is NOTHING
    assert p.decide(at(0.2, enabled=False), ASSIST, now=2.0, gesture="press").action is NOTHING
    assert p.decide(at(0.2), ASSIST, now=2.1, gesture="press") == Decision(CANCEL)


def test_a_press_counts_when_enable_was_up_as_the_assistance_started() -> None:
    p = policy()
    assistance_of_mine(p)
    assert p.decide(at(0.0, enabled=False), ASSIST, now=0.0, gesture="press").action is NOTHING
    assert p.decide(at(0.0), ASSIST, now=0.1, gesture="press") == Decision(CANCEL)


def test_attempts_repeat_every_retry_s_until_granted() -> None:
    p = policy(retry_s=0.25)
    assistance_of_mine(p)
    p.decide(at(0.0), ASSIST, now=0.0)
    assert p.decide(at(0.03), ASSIST, now=1.0).action is CANCEL
    # Refused (the completion ignores cancel): the stylus is back, the request stands.
    tries = [p.decide(at(0.0), ASSIST, now=1.0 + 0.05 * k).action for k in range(1, 21)]
    times = [1.0 + 0.05 * k for k, a in enumerate(tries, start=1) if a is CANCEL]
    assert times == pytest.approx([1.25, 1.5, 1.75, 2.0]), times
    assert all(a in (NOTHING, CANCEL) for a in tries)


def test_after_the_cancel_the_free_lease_is_taken_without_a_new_gesture() -> None:
    p = policy(retry_s=0.25)
    assistance_of_mine(p)
    p.decide(at(0.0), ASSIST, now=0.0)
    assert p.decide(at(0.03), ASSIST, now=0.1).action is CANCEL
    # The completion gave the lease back: nobody holds it; the stylus stands still.
    assert p.decide(at(0.03), "", now=0.2).action is NOTHING  # too soon after the cancel
    assert p.decide(at(0.03), "", now=0.36) == Decision(ACQUIRE)
    assert p.granted() is True  # counted as taking control back


def test_a_late_joiner_asks_once_per_assistance_whose_it_is() -> None:
    p = policy()
    p.observe(ASSIST, "assist")  # joined while a completion runs: nobody seen driving
    assert p.decide(at(0.0), ASSIST, now=0.0) == Decision(Action.ASK_OWNER, ASSIST)
    p.answer_owner(ASSIST, OTHER)  # another client accepted it
    for k in range(1, 6):
        assert p.decide(at(0.05 * k), ASSIST, now=0.3 * k).action is NOTHING
    # A new assistance (another holder): asked again; this time it is ours.
    p.observe("intent-2", "assist")
    assert p.decide(at(0.3), "intent-2", now=2.0) == Decision(Action.ASK_OWNER, "intent-2")
    p.answer_owner("intent-2", ME)
    assert p.decide(at(0.3), "intent-2", now=2.1).action is NOTHING  # the reference
    assert p.decide(at(0.35), "intent-2", now=2.2).action is CANCEL


def test_no_answer_counts_as_not_mine_and_is_not_asked_again() -> None:
    p = policy()
    p.observe(ASSIST, "assist")
    assert p.decide(at(0.0), ASSIST, now=0.0).action is Action.ASK_OWNER
    p.answer_owner(ASSIST, None)
    assert [p.decide(at(0.1 * k), ASSIST, now=k).action for k in range(5)] == [NOTHING] * 5


def test_an_accept_by_a_client_we_act_for_is_ours() -> None:
    p = policy()
    p.acts_for("viewer-1")  # the viewer's Accept button accepts for this operator
    p.observe(ASSIST, "assist")
    assert p.decide(at(0.0), ASSIST, now=0.0).action is Action.ASK_OWNER
    p.answer_owner(ASSIST, "viewer-1")
    assert p.decide(at(0.0), ASSIST, now=0.1).action is NOTHING
    assert p.decide(at(0.02), ASSIST, now=0.2).action is CANCEL


def test_seeing_another_operator_drive_makes_the_next_assistance_theirs() -> None:
    p = policy()
    p.drove()
    p.observe(OTHER, "teleop")  # we yielded, another operator took the lease and drove
    p.observe(ASSIST, "assist")  # then the other operator accepted
    p.decide(at(0.0), ASSIST, now=0.0)
    assert p.decide(at(0.1), ASSIST, now=0.1).action is NOTHING


def test_only_a_holder_seen_in_mode_assist_is_the_assistance() -> None:
    held = policy()
    held.drove()  # we drove last, then gave the lease away
    held.observe(OTHER, "hold")  # the holder has not commanded yet: the watchdog holds
    for k in range(4):
        assert held.decide(at(0.05 * k), OTHER, now=float(k)).action is NOTHING
    driving = policy()
    driving.observe(ASSIST, "assist")
    driving.observe(ASSIST, "teleop")  # the same client now drives as an operator
    driving.drove()  # and we drove since
    for k in range(4):
        assert driving.decide(at(0.05 * k), ASSIST, now=float(k)).action is NOTHING
