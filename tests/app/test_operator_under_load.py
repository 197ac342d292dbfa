"""``telesdm operator`` against ``telesdm server`` on a machine loaded by the test (issue 12).

Four busy processes run from the moment the operator takes the lease until it exits; the server
and the operator run at a lower priority the less loaded the machine was before (nice 10 on an
idle one, where a fair scheduler serves two sleepy processes well enough beside four hogs at
nice 0; nice 0 on a machine already at a load of 8 or more).
The scripted operator must touch its object from the required side, the lease held throughout
(every state names it the controller; it never ran out nor was taken anew), and the teleop
loop must report its overload rather than fail. Before issue 12 the script ran out first.
"""

from __future__ import annotations

import os
import re
import subprocess
import threading
import time
from pathlib import Path

import pytest

from telesdm.protocol import ArmState
from telesdm.protocol.bus import BusConfig
from telesdm.protocol.robot_link import RobotLink
from telesdm.protocol.scene import Scene
from tests.support.load import cpu_hog
from tests.support.processes import connect, start_cli, start_server, stop_process, wait_ready

pytestmark = pytest.mark.slow

TASK = "top_object"
HOG_PROCESSES = 4


def _niceness() -> int:
    """The server's and the operator's niceness: lower the busier the machine is already."""
    load = os.getloadavg()[0]
    return 10 if load < 4 else 5 if load < 8 else 0


class StateLog:
    """Every state an observer receives: (controller, touched, side), in order."""

    def __init__(self) -> None:
        self.states: list[tuple[str, str, str]] = []
        self.operator = threading.Event()  # a state named an operator as the controller
        self._lock = threading.Lock()

    def __call__(self, st: ArmState) -> None:
        with self._lock:
            self.states.append((st.controller, st.touched, st.side))
        if st.controller.startswith("operator-"):
            self.operator.set()

    def from_operator(self) -> list[tuple[str, str, str]]:
        """The states from the first that names an operator as the controller."""
        with self._lock:
            first = next(i for i, s in enumerate(self.states) if s[0].startswith("operator-"))
            return self.states[first:]


def test_the_scripted_operator_completes_its_task_on_a_loaded_machine(
    endpoint: str, tmp_path: Path
) -> None:
    task = Scene.load().task(TASK)
    nice = _niceness()
    server = start_server(endpoint, log=tmp_path / "server.log", nice=nice)
    operator: subprocess.Popen[bytes] | None = None
    op_log = tmp_path / "operator.log"
    try:
        wait_ready(endpoint, timeout_s=120.0)
        seen = StateLog()
        with (
            connect(BusConfig(connect=(endpoint,))) as session,
            RobotLink(session, client_id="observer") as observer,
        ):
            observer.on_state(seen)
            operator = start_cli(
                "operator", "--task", TASK, "--skill", "unskilled", "--connect", endpoint,
                "--timeout-s", "300", log=op_log, nice=nice,
            )  # fmt: skip
            assert seen.operator.wait(180.0), "the operator never took the lease"
            with cpu_hog(HOG_PROCESSES):
                t0 = time.monotonic()
                rc = operator.wait(timeout=420.0)
                loaded_s = time.monotonic() - t0
            states = seen.from_operator()
    finally:
        if operator is not None:
            stop_process(operator)
        stop_process(server)
    out = op_log.read_text()
    why = f"nice {nice}, {loaded_s:.0f} s under load"
    assert rc == 0, f"operator exited {rc} ({why}):\n{out[-3000:]}"
    assert f"task {TASK} done: touched {task.object} from {task.side}" in out, out[-3000:]
    # Overload is reported (in the final line and in the log), not fatal.
    late = re.search(r"overloaded: (\d+) of (\d+) ticks late", out)
    assert late is not None and int(late.group(1)) > 0, out[-3000:]
    assert "teleop loop overloaded" in out
    # The lease was held throughout: never lost, never taken anew (its time may have run out
    # on the operator's own clock, which counts from the request: then it renewed it) ...
    for sign in ("lease lost", "(re)acquired"):
        assert sign not in out, out[-3000:]
    # ... and the server named the operator the controller of every state until the touch.
    holder = states[0][0]
    touches = [
        i for i, (_, obj, side) in enumerate(states) if (obj, side) == (task.object, task.side)
    ]
    assert touches, (
        f"none of the {len(states)} states observed touches {task.object} from {task.side}"
    )
    touch = touches[0]
    wrong = {side for _, obj, side in states[:touch] if obj == task.object}
    assert not wrong, f"{task.object} was touched from {wrong} before {task.side}: the arm strayed"
    gaps = [i for i, (controller, _, _) in enumerate(states[:touch]) if controller != holder]
    assert not gaps, f"states {gaps[:5]} (of {touch}) name {states[gaps[0]][0]!r}, not {holder!r}"
