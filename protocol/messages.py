"""The messages every telesdm process exchanges; the module to import the contract from.

Each message is a dataclass: the common header (:mod:`~telesdm.protocol.header`) and a body;
the msgpack codec (:mod:`~telesdm.protocol.codec`) is re-exported here. See ``docs/protocol.md``.

Example:
    >>> msg = JointCommand(**Headers("pa10").next(), client="op", q=np.zeros(6, np.float32))
    >>> decode(encode(msg), JointCommand).seq
    1
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from telesdm.protocol.codec import (
    DECODE_REASONS,
    MAX_COMMAND_BYTES,
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    Message,
    ProtocolError,
    decode,
    encode,
    f32,
    register,
)
from telesdm.protocol.header import Header, Headers
from telesdm.protocol.keys import N_JOINTS, Keys, now_ns

__all__ = [
    "DECODE_REASONS",
    "MAX_COMMAND_BYTES",
    "MAX_MESSAGE_BYTES",
    "MESSAGE_TYPES",
    "N_JOINTS",
    "PROTOCOL_VERSION",
    "ArmState",
    "AssistReply",
    "AssistRequest",
    "Header",
    "Headers",
    "Health",
    "IntentEstimate",
    "JointCommand",
    "Keys",
    "LeaseReply",
    "LeaseRequest",
    "Message",
    "ProtocolError",
    "RobotInfo",
    "decode",
    "encode",
    "now_ns",
]

Mode = Literal["idle", "teleop", "assist", "hold"]
MODES: tuple[str, ...] = ("idle", "teleop", "assist", "hold")


# --------------------------------------------------------------------------------------------
# Messages


@dataclass(kw_only=True)
class JointCommand(Message):
    """A joint-position target from the lease holder.

    It proves nothing by itself: it travels with the tag of the lease's key (a Zenoh
    attachment, :class:`~telesdm.protocol.lease_key.LeaseKey`), which only the holder can make.

    Attributes:
        client: Id of the sender; must hold the control lease.
        q: Joint targets, array of shape (6,), radians.
    """

    TYPE: ClassVar[str] = "cmd"
    client: str
    q: np.ndarray = field(metadata=f32(N_JOINTS))


@dataclass(kw_only=True)
class ArmState(Message):
    """The arm as the server sees it, published at the state rate.

    Attributes:
        q, dq, tau: Joint positions (rad), velocities (rad/s), torques (N m); shape (6,).
        q_cmd: The joint target the controller is tracking; shape (6,).
        tool_pos: Tool-tip position in the world (= robot base) frame, metres; shape (3,).
        tool_quat: Tool-tip orientation, quaternion (w, x, y, z); shape (4,).
        force: Contact force on the tool tip, world frame, newtons; shape (3,).
        touched: Name of the scene object the tool touches, or ``""``.
        side: The side it is touched from (``front``, ``left``, ``top``, ...), or ``""``.
        mode: ``idle`` (no controller), ``teleop``, ``assist`` or ``hold`` (watchdog holds).
        controller: Id of the lease holder, or ``""``.
        cmd_seq: Sequence number of the last command applied (for round-trip measurement).
    """

    TYPE: ClassVar[str] = "state"
    q: np.ndarray = field(metadata=f32(N_JOINTS))
    dq: np.ndarray = field(metadata=f32(N_JOINTS))
    tau: np.ndarray = field(metadata=f32(N_JOINTS))
    q_cmd: np.ndarray = field(metadata=f32(N_JOINTS))
    tool_pos: np.ndarray = field(metadata=f32(3))
    tool_quat: np.ndarray = field(metadata=f32(4))
    force: np.ndarray = field(metadata=f32(3))
    touched: str = ""
    side: str = ""
    mode: str = "idle"
    controller: str = ""
    cmd_seq: int = -1


@dataclass(kw_only=True)
class LeaseRequest(Message):
    """Ask for, renew or give back the control lease.

    ``renew`` and ``release`` travel with the tag of the lease's key, like commands.

    Attributes:
        client: Id of the asking process (its liveliness token must exist).
        action: ``acquire``, ``renew`` or ``release``.
        duration_ms: Requested lease length; the server may shorten it.
        role: ``teleop`` or ``assist``; becomes the server's mode while the lease is held.
        key: For ``acquire``: the client's ephemeral Diffie-Hellman public value (256 bytes).
    """

    TYPE: ClassVar[str] = "lease_req"
    client: str
    action: str
    duration_ms: int = 2000
    role: str = "teleop"
    key: bytes = b""


@dataclass(kw_only=True)
class LeaseReply(Message):
    """The server's answer to a :class:`LeaseRequest`.

    Attributes:
        granted: Whether the asking client holds the lease now.
        holder: Current holder, or ``""``.
        expires_ns: When the lease runs out unless renewed (0 if none).
        reason: Why a request was refused, or ``""``.
        lease: When granted: the lease's public id (names it; proves nothing).
        key: When an ``acquire`` is granted: the server's ephemeral Diffie-Hellman public
            value, from which the client derives the lease's key. A granted reply travels with
            the tag of that key (the server derived the same key).
    """

    TYPE: ClassVar[str] = "lease_rep"
    granted: bool
    holder: str = ""
    expires_ns: int = 0
    reason: str = ""
    lease: str = ""
    key: bytes = b""


@dataclass(kw_only=True)
class RobotInfo(Message):
    """Static description served by the ``info`` queryable.

    Attributes:
        joint_names: The six joint names.
        q_min, q_max, v_max: Joint limits (rad) and velocity limits (rad/s); shape (6,).
        q_home: The neutral configuration the server starts in; shape (6,).
        urdf: The robot's URDF text, so a remote viewer can render it.
        scene: The task scene as a mapping (objects, tasks, approach sides; ``docs/server.md``).
        state_rate_hz: The rate states are published at.
    """

    TYPE: ClassVar[str] = "info"
    joint_names: list[str]
    q_min: np.ndarray = field(metadata=f32(N_JOINTS))
    q_max: np.ndarray = field(metadata=f32(N_JOINTS))
    v_max: np.ndarray = field(metadata=f32(N_JOINTS))
    q_home: np.ndarray = field(metadata=f32(N_JOINTS))
    urdf: str = ""
    scene: dict[str, Any] = field(default_factory=dict)
    state_rate_hz: float = 100.0


@dataclass(kw_only=True)
class IntentEstimate(Message):
    """The intention service's current belief about the operator's task.

    Attributes:
        classes: Task names; the arrays below follow this order.
        proba: Calibrated probability per task; shape (n_tasks,), sums to 1.
        belief: Belief value per task (thesis Eq. 8.5); shape (n_tasks,).
        label: The most probable task.
        confidence: Probability of ``label``.
        progress: Estimated share of the task done, 0..1.
        decided: Confident enough to offer completion.
        unknown: The motion is unlike every learnt task.
        novelty: Higher = less like any learnt task.
        offer: Completion of ``label`` is offered now.
        trajectory: Which motion the estimate is about: a new id whenever the service starts a
            new trajectory (the arm back home at rest, a ``reset`` request, the length bound),
            unique across restarts of the service (``<random prefix>-<count>``); ``""`` from
            a service older than the field.
        keyframes: Keyframes the tracker has read in this trajectory (grows with the motion).
        reason: ``""`` when ``decided``; else why not: ``threshold``, ``reach``,
            ``consecutive keyframes``, ``novelty gate`` or ``unknown``
            (``docs/intention.md``); a client shows a reason it does not know as it is.
    """

    TYPE: ClassVar[str] = "intent"
    classes: list[str]
    proba: np.ndarray = field(metadata=f32(None))
    belief: np.ndarray = field(metadata=f32(None))
    label: str = ""
    confidence: float = 0.0
    progress: float = 0.0
    decided: bool = False
    unknown: bool = False
    novelty: float = 0.0
    offer: bool = False
    trajectory: str = ""
    keyframes: int = 0
    reason: str = ""


@dataclass(kw_only=True)
class AssistRequest(Message):
    """Accept or cancel the offered completion, or ask for its state.

    Attributes:
        client: Who asks (the viewer or operator).
        action: ``accept``, ``cancel`` or ``status`` (changes nothing: the current state).
        task: The task being accepted (must match the current offer), or ``""`` for any.
    """

    TYPE: ClassVar[str] = "assist_req"
    client: str
    action: str
    task: str = ""


@dataclass(kw_only=True)
class AssistReply(Message):
    """State of the completion, replied to requests and published on ``assist/status``.

    Attributes:
        state: ``idle``, ``offered``, ``running``, ``done``, ``cancelled`` or ``failed``.
        task: The task concerned.
        success: Whether the task's object was touched from its required side (``done``).
        detail: Human-readable detail (why it failed or was cancelled).
        client: Who accepted the completion this state is about (``running``, ``done``,
            ``cancelled``, ``failed`` of a run; ``""`` otherwise): an operator's loop takes
            control back only from an assistance it accepted.
    """

    TYPE: ClassVar[str] = "assist_rep"
    state: str
    task: str = ""
    success: bool = False
    detail: str = ""
    client: str = ""


@dataclass(kw_only=True)
class Health(Message):
    """Health figures of one process, about once a second.

    Attributes:
        source: ``server``, ``client-<id>``, ``intent``.
        counters: Named counters (commands accepted, rejected by reason, loop overruns, ...).
        figures: Named float figures (publish jitter p99 ms, loop time p50 ms, ...).
    """

    TYPE: ClassVar[str] = "health"
    source: str
    counters: dict[str, int] = field(default_factory=dict)
    figures: dict[str, float] = field(default_factory=dict)


MESSAGE_TYPES: dict[str, type[Message]] = register(
    JointCommand,
    ArmState,
    LeaseRequest,
    LeaseReply,
    RobotInfo,
    IntentEstimate,
    AssistRequest,
    AssistReply,
    Health,
)
"""Every message type on the wire, by its ``t`` header."""
