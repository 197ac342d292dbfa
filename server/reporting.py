"""What the server tells the bus: the arm's state, its health and its description.

:class:`Reporter` assembles each :class:`~telesdm.protocol.ArmState` from the simulation and
the arm's control, :class:`~telesdm.protocol.Health` from the counters and the loop figures,
and the ``info`` reply, and publishes on the publishers the server bound to it.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from telesdm.protocol import ArmState, Headers, Health, RobotInfo, encode
from telesdm.protocol.scene import Scene
from telesdm.server.control import ArmControl
from telesdm.server.health import Counters, LoopStats
from telesdm.server.sim import ArmSim

__all__ = ["HEALTH_LOG_PERIOD_S", "Reporter"]

log = logging.getLogger(__name__)

HEALTH_LOG_PERIOD_S = 10.0
"""Health figures are published every ``health_period_s`` and logged at INFO this often."""


class Reporter:
    """The server's messages: states, health, info.

    Args:
        robot: Robot id of every header.
        sim: The simulation (read under the caller's simulation lock).
        scene: The scene the simulation was built from (for the ``info`` reply).
        control: The arm's controller and mode.
        counters: The server's counters (``states_published``, ``touched/<object>/<side>``).
        stats: The loop figures of the health messages.
        state_rate_hz: The state rate announced in the ``info`` reply.

    Attributes:
        states: Headers of the state stream (its ``seq`` counts the states of this run).
        replies: Headers of the server's query replies.
        info_payload: The encoded :class:`~telesdm.protocol.RobotInfo` (made once).
    """

    def __init__(
        self,
        robot: str,
        *,
        sim: ArmSim,
        scene: Scene,
        control: ArmControl,
        counters: Counters,
        stats: LoopStats,
        state_rate_hz: float,
    ) -> None:
        self.sim = sim
        self.control = control
        self.counters = counters
        self.stats = stats
        self.states = Headers(robot)
        self.replies = Headers(robot)
        self._state_pub: Any = None
        self._health_pub: Any = None
        self._next_health_log = 0.0
        lim = sim.limits
        self.info_payload = encode(
            RobotInfo(
                **self.replies.at(0),
                joint_names=list(sim.joint_names),
                q_min=lim.q_min,
                q_max=lim.q_max,
                v_max=lim.v_max,
                q_home=sim.q_home,
                urdf=sim.urdf_path.read_text(),
                scene=scene.to_dict(),
                state_rate_hz=state_rate_hz,
            )
        )

    def bind(self, state_pub: Any, health_pub: Any) -> None:
        """Publish states and health on these Zenoh publishers from now on."""
        self._state_pub, self._health_pub = state_pub, health_pub

    @property
    def bound(self) -> bool:
        """Whether publishers are bound (the server is started)."""
        return self._state_pub is not None

    def publish_state(self) -> None:
        """Read the arm and publish its state (call under the simulation lock)."""
        r = self.sim.read()
        msg = ArmState(
            **self.states.next(),
            q=r.q,
            dq=r.dq,
            tau=r.tau,
            q_cmd=self.sim.goal,
            tool_pos=r.tool_pos,
            tool_quat=r.tool_quat,
            force=r.force,
            touched=r.touched,
            side=r.side,
            mode=self.control.mode,
            controller=self.control.holder,
            cmd_seq=self.control.cmd_seq,
        )
        self._state_pub.put(encode(msg))
        self.counters.add("states_published")
        if r.touched:
            self.counters.add(f"touched/{r.touched}/{r.side or '-'}")

    def health(self, figures: dict[str, float]) -> Health:
        """The health message now, with ``figures`` (``{}`` in query replies)."""
        return Health(
            **self.states.at(self.states.seq),  # names the last state
            source="server",
            counters=self.counters.snapshot(),
            figures=figures,
        )

    def publish_health(self) -> None:
        """Publish the counters and the loop figures (call from the loop thread: its CPU
        time is a figure); log a summary at INFO every :data:`HEALTH_LOG_PERIOD_S`."""
        figures = self.stats.figures(self.counters.get("states_published"))
        figures["sim_time_s"] = self.sim.steps * self.sim.dt
        msg = self.health(figures)
        self._health_pub.put(encode(msg))
        now = time.monotonic()
        if now < self._next_health_log:
            log.debug("health %s %s", msg.counters, figures)
            return
        self._next_health_log = now + HEALTH_LOG_PERIOD_S
        c = msg.counters
        log.info(
            "health: mode=%s states=%d (%.0f/s) accepted=%d rejected=%s overruns=%d "
            "jitter p99=%.3f ms loop cpu=%.0f%%",
            self.control.mode,
            c.get("states_published", 0),
            figures.get("state_rate_hz", 0.0),
            c.get("accepted", 0),
            self.counters.rejected() or "{}",
            c.get("overruns", 0),
            figures.get("publish_jitter_p99_ms", 0.0),
            figures.get("loop_cpu_percent", 0.0),
        )
