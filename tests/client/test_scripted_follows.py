"""A real-time scripted operator follows the arm: it never plays its script ahead of an arm that
lags (a loaded machine), yet it goes on past what the arm cannot follow (issue 12)."""

from __future__ import annotations

import numpy as np

from telesdm.client.devices.scripted import ScriptedConfig, ScriptedDevice
from telesdm.kinematics import RobotModel

READ_S = 0.01  # the loop's period


class Clock:
    """A clock the test moves on itself, seconds."""

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def _play(dev: ClockedDevice, arm_speed_m_s: float, max_reads: int = 200_000) -> tuple[int, float]:
    """Read ``dev`` every 10 ms of its clock while an arm follows its target at up to
    ``arm_speed_m_s``; returns the reads until it stopped and the largest lag seen, m."""
    model = RobotModel.pa10()
    tool, rot = model.fk(model.q_home)
    clock = dev.clock
    worst = 0.0
    with dev:
        dev.observe(tool, rot)
        for n in range(max_reads):
            if dev.read() is None:
                return n, worst
            target = dev.tool_target
            if target is not None:
                step = target - tool
                dist = float(np.linalg.norm(step))
                move = min(dist, arm_speed_m_s * READ_S)
                tool = tool + (step / dist * move if dist > 0 else 0.0)
                dev.observe(tool, rot)
                worst = max(worst, dev.lag_m)
            clock.now_s += READ_S
    raise AssertionError(f"still playing after {max_reads} reads")


class ClockedDevice(ScriptedDevice):
    """A real-time scripted device on a :class:`Clock` of the test's."""

    def __init__(self, cfg: ScriptedConfig) -> None:
        self.clock = Clock()
        super().__init__(cfg, clock_s=self.clock)


def _device(**kw: object) -> ClockedDevice:
    cfg = ScriptedConfig(task="top_object", skill="unskilled", seed=0, realtime=True, **kw)  # type: ignore[arg-type]
    return ClockedDevice(cfg)


def test_the_script_waits_for_a_slow_arm_and_ends_only_when_the_arm_followed_it() -> None:
    planned = _play(_device(), arm_speed_m_s=10.0)[0]  # an arm that keeps up
    reads, worst = _play(dev := _device(), arm_speed_m_s=0.02)  # a tenth of the script's speed
    assert reads > 3 * planned, (reads, planned)
    assert dev.waited_s > 0 and dev.waits > 0
    assert worst < dev.cfg.follow_m + 0.01, worst  # led no further than one read past it


def test_without_following_the_script_runs_ahead_of_the_arm() -> None:
    """What it did before: the clock alone, the arm left far behind when the script ends."""
    planned = _play(_device(), arm_speed_m_s=10.0)[0]
    reads, worst = _play(_device(follow_m=0.0), arm_speed_m_s=0.02)
    assert abs(reads - planned) <= 2 and worst > 0.1, (reads, planned, worst)


def test_an_arm_that_stops_short_does_not_stop_the_script() -> None:
    """States that show no progress (an arm blocked short of its target) let the script go
    on after ``follow_states`` of them."""
    reads, _ = _play(dev := _device(follow_states=20), arm_speed_m_s=0.0)
    assert reads > 0 and dev.waits > 0  # it waited, then it went on to the end
