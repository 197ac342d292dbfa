"""Key expressions: what travels where, all under ``telesdm/<robot>/``."""

from __future__ import annotations

import time

__all__ = ["N_JOINTS", "Keys", "now_ns"]

N_JOINTS = 6
"""The PA10-6C has six joints; every joint array on the wire has this length."""


def now_ns() -> int:
    """Wall-clock time in nanoseconds, the unit of every ``stamp_ns`` on the wire."""
    return time.time_ns()


class Keys:
    """Zenoh key expressions of one robot, all under ``telesdm/<robot>/``.

    ========================  ===========  ==============================================
    key                       kind         payload
    ========================  ===========  ==============================================
    ``state``                 pub/sub      :class:`ArmState`, server -> all
    ``command``               pub/sub      :class:`JointCommand`, lease holder -> server
    ``info``                  queryable    reply :class:`RobotInfo` (URDF, limits, scene)
    ``lease``                 queryable    :class:`LeaseRequest` -> :class:`LeaseReply`
    ``intent``                pub/sub      :class:`IntentEstimate`, intention service -> all
    ``intent/query``          queryable    reply :class:`IntentEstimate` s (``?history=N``)
    ``assist``                queryable    :class:`AssistRequest` -> :class:`AssistReply`
    ``assist/status``         pub/sub      :class:`AssistReply`, on every change
    ``health``                pub/sub      :class:`Health`, about once a second
    ``alive/<role>/<id>``     liveliness   presence of each process (server, client, intent)
    ========================  ===========  ==============================================
    """

    def __init__(self, robot: str) -> None:
        self.robot = robot
        base = f"telesdm/{robot}"
        self.base = base
        self.state = f"{base}/state"
        self.command = f"{base}/command"
        self.info = f"{base}/info"
        self.lease = f"{base}/lease"
        self.intent = f"{base}/intent"
        self.intent_query = f"{base}/intent/query"
        self.assist = f"{base}/assist"
        self.assist_status = f"{base}/assist/status"
        self.health = f"{base}/health"
        self.alive_all = f"{base}/alive/**"

    def alive(self, role: str, ident: str) -> str:
        """Liveliness token key of one process, e.g. ``telesdm/pa10/alive/client/op-1a2b3c``."""
        return f"{self.base}/alive/{role}/{ident}"
