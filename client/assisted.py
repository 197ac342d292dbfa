"""A headless operator that accepts the intention service's offer (``--accept-offer``).

The scripted operator drives through its :class:`~telesdm.client.teleop.TeleopLoop` until the
intention service offers to complete a task (:func:`drive_until_offer`); it then gives the
lease back and accepts, and the service drives the arm to the end of the remembered motion
(:func:`accept_and_wait`). ``telesdm operator --accept-offer`` and ``telesdm demo --headless``
are this, on their own Zenoh session or on the demo's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from telesdm.client.teleop import TeleopLoop
    from telesdm.protocol import ArmState
    from telesdm.protocol.intent_link import IntentClient
    from telesdm.protocol.robot_link import RobotLink
    from telesdm.protocol.scene import Scene

__all__ = ["AssistOutcome", "FreshTouch", "accept_and_wait", "drive_until_offer"]


class FreshTouch:
    """Whether a state shows ``task`` done by a touch that began during this run.

    A touch that is already there when the run starts (the run before ended on the object)
    does not count: the task's object must first be seen untouched. Call it with every state.
    """

    def __init__(self, scene: Scene, task: str) -> None:
        self.scene, self.task = scene, task
        self._seen_untouched = False

    def __call__(self, st: ArmState | None) -> bool:
        if st is None or not self.task:
            return False
        done = self.scene.task_done(self.task, st.touched, st.side)
        self._seen_untouched = self._seen_untouched or not done
        return done and self._seen_untouched


@dataclass(frozen=True)
class AssistOutcome:
    """How an accepted completion ended.

    Attributes:
        ok: The completion finished ``done`` with success, for the expected task.
        message: One line for the operator.
    """

    ok: bool
    message: str


def drive_until_offer(
    loop: TeleopLoop,
    intent: IntentClient,
    scene: Scene,
    task: str,
    deadline: float,
    lockstep: bool = False,
) -> tuple[str, str]:
    """Drive until the service offers a known task, then stop the loop (the lease goes back).

    Args:
        loop: A begun teleop loop.
        intent: The intention client on the same bus.
        scene: The server's scene (to notice the operator finishing on its own).
        task: The operator's task (``""``: unknown).
        deadline: ``time.monotonic()`` by which an offer must have come.
        lockstep: Step a lockstep server with every tick.

    Returns:
        ``(offered task, "")``, or ``("", why there is none)``.
    """
    period = 1.0 / loop.config.rate_hz
    offered, why = "", ""
    done_here = FreshTouch(scene, task)
    try:
        while time.monotonic() < deadline:
            tick = time.monotonic()
            st = loop.tick(lockstep=lockstep) or loop.link.state()
            est = intent.latest
            if est is not None and est.offer and not est.unknown:
                offered = est.label
                break
            if st is not None and done_here(st):
                why = f"the operator touched {st.touched} from {st.side} before any offer"
                break
            if loop.device_stopped:
                why = "the device stopped before any offer"
                break
            if not lockstep:
                time.sleep(max(0.0, period - (time.monotonic() - tick)))
        else:
            why = "no offer in time"
    finally:
        loop.stop()  # gives the lease back: the service takes it to complete
    return offered, why


def accept_and_wait(
    intent: IntentClient, link: RobotLink, offered: str, task: str, deadline: float
) -> AssistOutcome:
    """Accept the offer of ``offered`` and wait for the completion to end.

    Args:
        intent: The intention client.
        link: A link to the robot (to report what was touched).
        offered: The offered task.
        task: The task the operator meant (``""``: any).
        deadline: ``time.monotonic()`` by which the completion must have ended.
    """
    status_seq = intent.status.seq if intent.status is not None else -1
    reply = intent.accept(offered)
    if reply is None or reply.state in ("failed", "cancelled"):
        return AssistOutcome(False, f"the service refused: {reply.detail if reply else 'no reply'}")
    final = intent.wait_status(
        ("done", "failed", "cancelled"), max(1.0, deadline - time.monotonic()), status_seq
    )
    if final is None:
        return AssistOutcome(False, "the completion did not finish in time")
    st = link.state()
    touched = f"touched {st.touched or 'nothing'} from {st.side or '-'}" if st else ""
    ok = final.state == "done" and final.success and (not task or final.task == task)
    return AssistOutcome(
        ok, f"completion {final.state}: task {final.task}, success {final.success}; {touched}"
    )
