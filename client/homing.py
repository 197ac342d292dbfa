"""Bring the arm to a pose and to rest before a run (``telesdm record``, ``telesdm operator``).

Every demonstration of Table 7.1 starts at the arm's home pose, and so does every run that the
intention service can recognise (it starts a new trajectory when the arm rests at home). A run
that starts where the last one ended -- touching an object -- would be done before it moved,
and no offer would come. :func:`go_home` takes the lease and drives the arm home first.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np

from telesdm.client.devices.base import quat_to_matrix
from telesdm.errors import TelesdmError
from telesdm.protocol import ArmState

if TYPE_CHECKING:
    from telesdm.client.teleop import TeleopLoop

__all__ = ["go_home", "move_to"]

log = logging.getLogger(__name__)


def move_to(
    loop: TeleopLoop,
    q_goal: np.ndarray,
    tol_rad: float = 2e-3,
    max_steps: int = 800,
    retract_m: float = 0.12,
    lockstep: bool = True,
) -> ArmState:
    """Drive the arm to ``q_goal`` (joint targets; the server limits velocity) and wait until it
    is there and at rest. The loop must hold the lease.

    The tool first backs off ``retract_m`` along its own axis (out of the object it may be
    touching), so the joint-space move home does not sweep through the object. In lockstep
    each command advances the simulation one control period; in real time the targets are sent
    at the loop's rate, ``max_steps`` of them at most.
    """
    period = 1.0 / loop.cfg.rate_hz

    def command(q: np.ndarray) -> ArmState | None:
        if lockstep:
            return loop.link.step(q, timeout_s=loop.cfg.step_timeout_s)
        t0 = time.monotonic()
        st = loop.link.wait_state(timeout_s=1.0, cmd_seq=loop.link.send(q))
        time.sleep(max(0.0, period - (time.monotonic() - t0)))
        return st

    st = loop.last_state
    if st is not None and retract_m > 0:
        pos = np.asarray(st.tool_pos, float)
        rot = quat_to_matrix(st.tool_quat)
        res = loop.ik.solve(pos - retract_m * rot[:, 2], rot, q_init=np.asarray(st.q, float))
        if res.pos_err_m < 0.01:
            for _ in range(200):
                st = command(res.q) or st
                if float(np.max(np.abs(np.asarray(st.q) - res.q))) < 0.01:
                    break
    for _ in range(max_steps):
        st = command(q_goal) or st
        if (
            st is not None
            and float(np.max(np.abs(np.asarray(st.q) - q_goal))) < tol_rad
            and float(np.max(np.abs(st.dq))) < 0.05
        ):
            break
    else:
        at = None if st is None else np.round(np.asarray(st.q), 3)
        log.warning("arm did not reach %s (at %s)", np.round(q_goal, 3), at)
    if st is None:
        raise TelesdmError("no state from the robot server while moving the arm")
    loop._accept_state(st)
    return st


def go_home(
    loop: TeleopLoop, q_home: np.ndarray, lockstep: bool = False, timeout_s: float = 10.0
) -> ArmState | None:
    """Take the lease and drive the arm to ``q_home`` and to rest, before :meth:`TeleopLoop.begin`.

    Returns the state at home, or ``None`` when another client holds the lease (the arm is
    theirs: nothing is moved, and the loop will watch).

    Raises:
        TelesdmError: No state from the robot server.
    """
    link = loop.link
    if not link.holds_lease:
        rep = link.acquire(loop.cfg.lease_ms, timeout_s=timeout_s)
        if not rep.granted:
            log.warning("not bringing the arm home: the lease is held by %r", rep.holder)
            return None
    q_home = np.asarray(q_home, float)
    # A lockstep server publishes only in answer to commands: the first one aims home already.
    st = link.state() or link.wait_state(timeout_s=0.5)
    if st is None and lockstep:
        st = link.step(q_home, timeout_s=loop.cfg.step_timeout_s)
    if st is None:
        raise TelesdmError(f"no state from robot server {link.robot!r}")
    loop._accept_state(st)
    st = move_to(loop, q_home, tol_rad=5e-3, lockstep=lockstep)
    log.info("arm at home")
    return st
