"""Who drives the arm, without a bus: lease changes, the watchdog and the mode of the states."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from telesdm.protocol import Headers, JointCommand, Scene
from telesdm.server.control import ArmControl
from telesdm.server.health import Counters
from telesdm.server.lease import LeaseManager
from telesdm.server.sim import ArmSim
from tests.support.lease import LeaseClient


class Clock:
    ns = 1_000_000_000

    def __call__(self) -> int:
        return self.ns


@pytest.fixture
def sim() -> Iterator[ArmSim]:
    sim = ArmSim(Scene.load())
    yield sim
    sim.close()


def _command(headers: Headers, q: np.ndarray) -> JointCommand:
    return JointCommand(**headers.next(), client="op", q=q.astype(np.float32))


def test_watchdog_holds_the_arm_and_the_next_command_resumes(sim: ArmSim) -> None:
    counters = Counters()
    leases = LeaseManager(clock_ns=Clock())
    leases.client_alive("op", "client")
    control = ArmControl(sim, leases, counters, watchdog_ms=200)
    assert control.supervise(0.0, watchdog=True), "the first supervision is a change"
    assert control.mode == "idle" and not control.supervise(0.0, watchdog=True)

    assert LeaseClient(leases, "op").acquire(2000, "assist").granted
    assert control.supervise(0.0, watchdog=True), "a new holder is a change"
    assert (control.mode, control.holder) == ("assist", "op")
    target = sim.q_home + 0.3
    control.apply(_command(Headers("pa10"), target), now=0.0)
    np.testing.assert_allclose(sim.goal, target, atol=1e-6)
    sim.step(5)  # the setpoint has moved a little towards the target

    assert not control.supervise(0.15, watchdog=True), "150 ms of silence is within 200 ms"
    assert control.supervise(0.25, watchdog=True) and control.mode == "hold"
    assert counters.get("watchdog_trips") == 1
    held = sim.goal
    assert np.abs(held - target).max() > 0.1, "the goal became the setpoint, short of the target"
    assert not control.supervise(1.0, watchdog=True), "a trip is counted once"

    control.apply(_command(Headers("pa10"), target), now=1.0)
    assert control.mode == "assist" and control.cmd_seq == 1


def test_a_lease_that_ends_holds_the_arm_and_goes_idle(sim: ArmSim) -> None:
    clock = Clock()
    leases = LeaseManager(clock_ns=clock)
    leases.client_alive("op", "client")
    control = ArmControl(sim, leases, Counters(), watchdog_ms=200)
    LeaseClient(leases, "op").acquire(500, "teleop")
    control.supervise(0.0, watchdog=False)
    control.apply(_command(Headers("pa10"), sim.q_home + 0.3), now=0.0)
    sim.step(5)

    clock.ns += 600_000_000  # the lease ran out unrenewed
    assert control.supervise(0.6, watchdog=False)
    assert (control.mode, control.holder) == ("idle", "")
    np.testing.assert_allclose(sim.goal, sim.read().setpoint, atol=1e-9)
    assert not control.supervise(0.7, watchdog=False)
