"""Settings of the robot server (``telesdm server``): :class:`ServerConfig`.

Importing it loads neither pybullet nor the simulation, so the CLI can build ``--help`` from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from telesdm.errors import ConfigError
from telesdm.protocol.bus import BusConfig
from telesdm.server.mobile_config import OFFICE_SCENE, OfficeConfig

__all__ = ["DEFAULT_Q_HOME", "ServerConfig"]

DEFAULT_Q_HOME = (0.0, 0.5235987755982988, 1.5707963267948966, 0.0, 1.0471975511965976, 0.0)
"""The neutral, non-singular start pose (rad): S2 30°, E1 90°, W1 60° -- the tool points straight
down, its tip about 0.64 m in front of the base (the same pose as ``RobotModel.pa10().q_home``)."""


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Settings of ``telesdm server``.

    A bus with neither ``listen`` nor ``connect`` endpoints listens on
    ``tcp/127.0.0.1:7447`` (a server must be reachable somewhere).
    """

    bus: BusConfig = field(default_factory=BusConfig)
    rate_hz: float = field(default=100.0, metadata={"help": "state publish / control rate"})
    physics_hz: float = field(default=1000.0, metadata={"help": "physics step rate"})
    lockstep: bool = field(
        default=False, metadata={"help": "advance one control period per command (deterministic)"}
    )
    watchdog_ms: float = field(
        default=200.0, metadata={"help": "hold the arm when commands stop this long"}
    )
    lease_max_ms: int = field(default=10_000, metadata={"help": "longest lease granted"})
    max_command_age_ms: float = field(
        default=500.0,
        metadata={
            "help": "reject commands arriving this much later than the holder's fastest "
            "(its clock offset cancels; 0: no check)"
        },
    )
    scene: Path | None = field(
        default=None,
        metadata={"help": "scene TOML (default: thesis); 'office': the mobile base's office floor"},
    )
    office: OfficeConfig = field(default_factory=OfficeConfig)
    urdf: Path | None = field(default=None, metadata={"help": "robot URDF (default: PA10-6C)"})
    q_home: tuple[float, ...] = field(
        default=DEFAULT_Q_HOME, metadata={"help": "start joint configuration, rad"}
    )
    health_period_s: float = field(default=1.0, metadata={"help": "health publication period"})
    realtime_priority: int = field(
        default=0,
        metadata={"help": "SCHED_FIFO priority of the loop thread (1-99; 0: normal scheduling)"},
    )
    switch_interval_ms: float = field(
        default=0.0,
        metadata={
            "help": "CPython thread switch interval while the server runs (sys.setswitchinterval; "
            "process-wide); 0: leave the interpreter's (5 ms)"
        },
    )
    state_congestion: Literal["drop", "block"] = field(
        default="drop",
        metadata={"help": "state publisher congestion control (block never loses a state)"},
    )

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError("rate_hz", self.rate_hz, "must be > 0")
        if not self.physics_hz >= self.rate_hz:
            raise ConfigError("physics_hz", self.physics_hz, f"must be >= rate_hz={self.rate_hz}")
        if not self.watchdog_ms > 0:
            raise ConfigError("watchdog_ms", self.watchdog_ms, "must be > 0")
        if len(self.q_home) != 6:
            raise ConfigError("q_home", self.q_home, "expected 6 joint angles")
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError("realtime_priority", self.realtime_priority, "must be in 0..99")
        if not 0 <= self.switch_interval_ms <= 100:
            raise ConfigError("switch_interval_ms", self.switch_interval_ms, "must be in 0..100")
        if not self.health_period_s > 0:
            raise ConfigError("health_period_s", self.health_period_s, "must be > 0")
        for name in ("scene", "urdf"):  # found at start-up, not as a traceback later
            path = getattr(self, name)
            if name == "scene" and self.office_scene:
                continue
            if path is not None and not path.is_file():
                reason = "not a file" if path.exists() else "no such file"
                raise ConfigError(name, str(path), reason)

    @property
    def office_scene(self) -> bool:
        """Whether ``--scene office`` runs the mobile base (:mod:`telesdm.server.mobile_base`)."""
        return self.scene is not None and str(self.scene) == OFFICE_SCENE

    @property
    def steps_per_period(self) -> int:
        """Physics steps per control period."""
        return max(1, round(self.physics_hz / self.rate_hz))
