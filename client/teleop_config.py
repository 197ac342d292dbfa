"""The settings of the teleop loop, with units, checked when made."""

from __future__ import annotations

from dataclasses import dataclass, field

from telesdm.errors import ConfigError

__all__ = ["TeleopConfig"]


@dataclass(frozen=True, kw_only=True)
class TeleopConfig:
    """Settings of the teleop loop."""

    rate_hz: float = field(default=100.0, metadata={"help": "control rate"})
    lease_ms: int = field(default=2000, metadata={"help": "control lease length (renewed)"})
    track_orientation: bool = field(
        default=True, metadata={"help": "IK on the full tool pose (else position only)"}
    )
    accept_pos_err_m: float = field(
        default=0.01, metadata={"help": "IK results worse than this keep the last command"}
    )
    force_gain_n_per_m: float = field(default=200.0, metadata={"help": "force feedback gain"})
    max_force_n: float = field(default=7.9, metadata={"help": "force feedback limit"})
    takeover_m: float = field(
        default=0.01, metadata={"help": "stylus motion that takes control back from assistance"}
    )
    takeover_retry_s: float = field(
        default=0.25, metadata={"help": "time between two attempts to take control back"}
    )
    reconnect_gap_s: float = field(
        default=0.5, metadata={"help": "no state this long: the server is gone"}
    )
    step_timeout_s: float = field(
        default=5.0, metadata={"help": "lockstep: wait this long for a command's state"}
    )
    acquire_on_start: bool = field(
        default=True,
        metadata={"help": "take the lease at start (else when the stylus first moves)"},
    )

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError("rate_hz", self.rate_hz, "must be > 0")
        for name in (
            "accept_pos_err_m",
            "lease_ms",
            "takeover_m",
            "takeover_retry_s",
            "reconnect_gap_s",
            "step_timeout_s",
        ):
            value = getattr(self, name)
            if not value > 0:  # also refuses NaN
                raise ConfigError(name, value, "must be > 0")
        for name in ("force_gain_n_per_m", "max_force_n"):
            value = getattr(self, name)
            if not value >= 0:
                raise ConfigError(name, value, "must be >= 0")
