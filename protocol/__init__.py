"""telesdm.protocol: every contract between the processes.

What travels on which key (:mod:`~telesdm.protocol.keys`, :mod:`~telesdm.protocol.messages`
with their :mod:`~telesdm.protocol.header`, the msgpack :mod:`~telesdm.protocol.codec`), how a
process joins the bus (:mod:`~telesdm.protocol.bus`, the only module that opens a Zenoh
session), the lease's key (:mod:`~telesdm.protocol.lease_key`), the two client links
(:class:`RobotLink`, :class:`IntentClient`), the mobile base's keys and messages
(:mod:`~telesdm.protocol.mobile`), the scene, and the file formats that cross process
boundaries. See ``docs/protocol.md``.
"""

from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from telesdm.protocol.codec import (
    DECODE_REASONS,
    MAX_COMMAND_BYTES,
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    Message,
    ProtocolError,
    decode,
    encode,
)
from telesdm.protocol.header import Header, Headers
from telesdm.protocol.intent_link import IntentClient
from telesdm.protocol.keys import N_JOINTS, Keys, now_ns
from telesdm.protocol.lease_key import KeyExchange, LeaseKey
from telesdm.protocol.messages import MESSAGE_TYPES as _ARM_MESSAGE_TYPES
from telesdm.protocol.messages import (
    ArmState,
    AssistReply,
    AssistRequest,
    Health,
    IntentEstimate,
    JointCommand,
    LeaseReply,
    LeaseRequest,
    RobotInfo,
)
from telesdm.protocol.mobile import (
    MOBILE_MESSAGE_TYPES,
    BaseState,
    EdgeSlices,
    LaserScan,
    MobileKeys,
    RoomBelief,
)
from telesdm.protocol.robot_link import LinkError, RobotLink
from telesdm.protocol.scene import Scene

MESSAGE_TYPES = {**_ARM_MESSAGE_TYPES, **MOBILE_MESSAGE_TYPES}
"""``{TYPE: class}`` of every message: the arm's (:mod:`~telesdm.protocol.messages`) and the
mobile base's (:mod:`~telesdm.protocol.mobile`)."""

__all__ = [
    "DECODE_REASONS",
    "DEFAULT_ENDPOINT",
    "MAX_COMMAND_BYTES",
    "MAX_MESSAGE_BYTES",
    "MESSAGE_TYPES",
    "MOBILE_MESSAGE_TYPES",
    "N_JOINTS",
    "PROTOCOL_VERSION",
    "ArmState",
    "AssistReply",
    "AssistRequest",
    "BaseState",
    "BusConfig",
    "EdgeSlices",
    "Header",
    "Headers",
    "Health",
    "IntentClient",
    "IntentEstimate",
    "JointCommand",
    "KeyExchange",
    "Keys",
    "LaserScan",
    "LeaseKey",
    "LeaseReply",
    "LeaseRequest",
    "LinkError",
    "Message",
    "MobileKeys",
    "ProtocolError",
    "RobotInfo",
    "RobotLink",
    "RoomBelief",
    "Scene",
    "decode",
    "encode",
    "now_ns",
    "open_session",
]
