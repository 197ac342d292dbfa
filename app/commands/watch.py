"""``telesdm watch``: follow the live estimates of a robot's intention service.

Usage::

    telesdm watch --connect tcp/127.0.0.1:7447          # a line when the estimate changes
    telesdm watch --once --json                          # the current estimate, one JSON line
    telesdm watch --history 50                           # the 50 latest, oldest first

A line: the leading task (``-``: none leads), its probability, the progress, the flags (decided,
offer, unknown; else why not decided), keyframes read, the trajectory id, every task's
probability; ``--json``: one JSON object per estimate (``docs/intention.md``).
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from telesdm.errors import ConfigError
from telesdm.protocol import IntentEstimate
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from telesdm.protocol.intent_link import IntentClient

__all__ = ["EstimatePrinter", "WatchConfig", "estimate_json", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class WatchConfig:
    """Settings of ``telesdm watch``."""

    bus: BusConfig = field(default_factory=BusConfig)
    once: bool = field(default=False, metadata={"help": "print the current estimate and exit"})
    history: int = field(
        default=0,
        metadata={"help": "print the N latest estimates the service kept and exit (0: follow)"},
    )
    json: bool = field(default=False, metadata={"help": "one JSON object per line"})
    interval_s: float = field(
        default=1.0,
        metadata={
            "help": "following: a line when the task or a flag changes, else at most one per"
            " this many seconds (0: every estimate)"
        },
    )
    timeout_s: float = field(
        default=5.0, metadata={"help": "--once and --history: wait this long for an answer"}
    )

    def __post_init__(self) -> None:
        if self.history < 0:
            raise ConfigError("history", self.history, "must be >= 0")
        if self.once and self.history:
            raise ConfigError("history", self.history, "--once and --history exclude each other")
        if not self.interval_s >= 0:
            raise ConfigError("interval_s", self.interval_s, "must be >= 0")
        if not self.timeout_s > 0:
            raise ConfigError("timeout_s", self.timeout_s, "must be > 0")


def estimate_json(est: IntentEstimate) -> dict[str, Any]:
    """An estimate as a JSON-ready dict: the header, the leading task (``""``: none leads),
    its confidence, the progress, the flags, the trajectory id, the keyframe count, why it is
    not decided (``""``: it is) and ``proba`` / ``belief`` by task."""
    return {
        "robot": est.robot,
        "seq": est.seq,
        "stamp_ns": est.stamp_ns,
        "label": est.label,
        "confidence": round(float(est.confidence), 4),
        "progress": round(float(est.progress), 4),
        "decided": bool(est.decided),
        "offer": bool(est.offer),
        "unknown": bool(est.unknown),
        "novelty": round(float(est.novelty), 4),
        "trajectory": est.trajectory,
        "keyframes": int(est.keyframes),
        "reason": est.reason,
        "proba": {c: round(float(p), 4) for c, p in zip(est.classes, est.proba, strict=True)},
        "belief": {c: round(float(b), 4) for c, b in zip(est.classes, est.belief, strict=True)},
    }


class EstimatePrinter:
    """Print estimates as lines: when the task, a flag, the reason or the trajectory changes,
    and otherwise at most every ``interval_s`` (``None``: only on a change; 0: every estimate).

    Args:
        t0: The time lines count from (``time.monotonic()``), seconds.
        interval_s: See above.
        as_json: Print :func:`estimate_json` objects instead of text.
        out: Where the lines go (default: stdout).
    """

    def __init__(
        self,
        t0: float,
        interval_s: float | None = None,
        as_json: bool = False,
        out: TextIO | None = None,
    ) -> None:
        self.t0 = t0
        self.interval_s = interval_s
        self.as_json = as_json
        self.out = out
        self.last: tuple[str, bool, bool, bool, str, str] | None = None
        self._t_last = -float("inf")
        self._lock = threading.Lock()

    def __call__(self, est: IntentEstimate) -> None:
        key = (
            est.label,
            bool(est.decided),
            bool(est.offer),
            bool(est.unknown),
            est.reason,
            est.trajectory,
        )
        now = time.monotonic()
        with self._lock:
            due = self.interval_s is not None and now - self._t_last >= self.interval_s
            if key == self.last and not due:
                return
            self.last, self._t_last = key, now
            print(self.line(est, now - self.t0), file=self.out or sys.stdout, flush=True)

    def line(self, est: IntentEstimate, t_s: float) -> str:
        """One estimate as the line this printer prints (``t_s``: seconds since ``t0``)."""
        if self.as_json:
            return json.dumps(estimate_json(est))
        flags = " ".join(
            name
            for name, on in (
                ("decided", est.decided),
                ("offer", est.offer),
                ("unknown", est.unknown),
            )
            if on
        )
        if not est.decided and est.reason:
            flags = f"{flags} not decided ({est.reason})".lstrip()
        bars = "  ".join(f"{c}={p:.2f}" for c, p in zip(est.classes, est.proba, strict=True))
        return (
            f"[{t_s:6.2f} s] {est.label or '-':<18} "
            f"conf {est.confidence:.2f} progress {est.progress:.0%} {flags:<15} | "
            f"kf {est.keyframes} traj {est.trajectory or '-'} | {bars}"
        )


def main(cfg: WatchConfig) -> int:
    """Print the current estimate (``--once``), the latest ones (``--history``), or follow them
    until interrupted.

    Returns:
        0; 1 when ``--once`` or ``--history`` got no answer within ``timeout_s``.
    """
    bus = cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,))
    printer = EstimatePrinter(time.monotonic(), cfg.interval_s, as_json=cfg.json)
    with open_session(bus) as session, IntentClient(session, robot=bus.robot) as intent:
        if cfg.once or cfg.history:
            got = _ask(intent, cfg)
            for est in got:
                print(printer.line(est, 0.0), flush=True)
            if not got:
                log.error(
                    "no intention service of robot %r answered within %g s",
                    bus.robot,
                    cfg.timeout_s,
                )
            return 0 if got else 1
        log.info("following the estimates of robot %r (Ctrl-C stops)", bus.robot)
        intent.on_estimate(printer)
        threading.Event().wait()
    return 0


def _ask(intent: IntentClient, cfg: WatchConfig) -> list[IntentEstimate]:
    """The service's answer, asked again until ``timeout_s`` (a service that is still starting
    does not answer yet)."""
    deadline = time.monotonic() + cfg.timeout_s
    while True:
        left = max(0.1, deadline - time.monotonic())
        got = intent.history(cfg.history, timeout_s=min(left, 2.0))
        if got or time.monotonic() >= deadline:
            return got
        time.sleep(min(0.25, max(0.0, deadline - time.monotonic())))
