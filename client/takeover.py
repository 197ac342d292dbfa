"""The lease take-over policy: when an operator without the lease should take it. No Zenoh.

:class:`TakeoverPolicy` is fed what a teleop loop sees -- each state's controller and mode, the
stylus samples, the time -- and answers with a :class:`Decision`: do nothing, ask whose
assistance holds the lease, acquire a free lease, or cancel the assistance and acquire. The
loop executes the decision (``docs/client.md``, "Taking control").
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

import numpy as np

from telesdm.client.devices.base import StylusSample

__all__ = ["Action", "Decision", "Gesture", "TakeoverPolicy"]

Gesture = Literal["motion", "press"]
"""How the operator asks for control back (:attr:`StylusDevice.takeover_gesture`)."""


class Action(enum.Enum):
    """What the loop should do now."""

    NOTHING = "nothing"
    ASK_OWNER = "ask_owner"
    """Ask the intention service who accepted the assistance; answer with
    :meth:`TakeoverPolicy.answer_owner`, then decide again."""
    ACQUIRE = "acquire"
    CANCEL_AND_ACQUIRE = "cancel_and_acquire"
    """Send ``cancel`` to the intention service, then acquire the lease."""


@dataclass(frozen=True)
class Decision:
    """A decision of :meth:`TakeoverPolicy.decide`.

    Attributes:
        action: What to do.
        holder: The assistance's client id (:attr:`Action.ASK_OWNER`), else ``""``.
    """

    action: Action
    holder: str = ""


_NOTHING = Decision(Action.NOTHING)


@dataclass
class _Watch:
    """What a loop without the lease has seen since it lost it, or since the assistance started.

    Attributes:
        free_pos: Stylus position when the lease was first seen free (``None`` while held).
        assist_holder: The assistance's client id, ``""`` while no assistance holds the lease.
        pos: Stylus position when the assistance started, shape (3,), metres.
        released: The enable button has been up since then (the ``press`` gesture).
        armed: The operator asked for control back; attempts repeat until granted.
        last_try: Time of the last attempt, seconds (the clock of ``decide``'s ``now``).
    """

    free_pos: np.ndarray | None = None
    assist_holder: str = ""
    pos: np.ndarray | None = None
    released: bool = False
    armed: bool = False
    last_try: float = -np.inf

    def reset(self, holder: str = "", sample: StylusSample | None = None) -> None:
        self.assist_holder = holder
        self.pos = None if sample is None else np.asarray(sample.pos, float).copy()
        self.released = sample is not None and not sample.enabled
        self.armed = False
        self.last_try = -np.inf


class TakeoverPolicy:
    """The take-over state machine of one operator (one teleop loop).

    A free lease is taken when the stylus moves by more than ``takeover_m`` with enable held.
    A lease held by the *assistance* (a controller seen in mode ``assist``) is taken back only
    if the assistance is this operator's -- it drove last, or (not having driven since it
    started) the service says one of its :attr:`principals` accepted it -- and only on the
    device's gesture counted from when the assistance started: ``"motion"`` (the stylus moved
    by more than ``takeover_m`` with enable held) or ``"press"`` (a fresh press of enable).
    Attempts repeat at most every ``retry_s`` until granted. Another operator's lease is left
    alone.

    Args:
        client_id: This operator's client id (its link's).
        takeover_m: Stylus motion that asks for the lease, metres.
        retry_s: Shortest time between two attempts, seconds.

    Example:
        >>> from telesdm.client.devices.base import StylusSample
        >>> policy = TakeoverPolicy("op-1", takeover_m=0.01, retry_s=0.25)
        >>> def at(x):  # a sample with enable held, x metres along the device's x axis
        ...     return StylusSample(0.0, np.array([x, 0.0, 0.0]), np.array([1.0, 0, 0, 0]), 1)
        >>> policy.decide(at(0.0), controller="", now=0.0).action  # a free lease: where is it?
        <Action.NOTHING: 'nothing'>
        >>> policy.decide(at(0.02), controller="", now=0.1).action  # moved 2 cm: take it
        <Action.ACQUIRE: 'acquire'>
    """

    def __init__(self, client_id: str, takeover_m: float = 0.01, retry_s: float = 0.25) -> None:
        self.client_id = client_id
        self.takeover_m = takeover_m
        self.retry_s = retry_s
        self.principals = {client_id}
        """Clients whose accepts count as this operator's (itself, a viewer acting for it)."""
        self._watch: _Watch | None = None
        # Mode (``teleop`` / ``assist``) each lease holder was last seen driving in, and the
        # last operator (``teleop`` controller) seen: who an assistance took over from.
        self._roles: dict[str, str] = {}
        self._last_operator: str | None = None
        self._owner_check: tuple[str, bool] | None = None  # (assistance holder, accepted by us)

    def acts_for(self, client_id: str) -> None:
        """Count ``client_id``'s accepts as this operator's."""
        self.principals.add(client_id)

    def observe(self, controller: str, mode: str) -> None:
        """A new state: ``controller`` (``""``: nobody) holds the lease, the server is in ``mode``."""
        if controller and mode in ("teleop", "assist"):
            self._roles[controller] = mode
            if mode == "teleop":
                self._last_operator = controller

    def drove(self) -> None:
        """This operator holds the lease, or just gave it to the assistance: it drove last."""
        self._watch = None
        self._last_operator = self.client_id

    def granted(self) -> bool:
        """The acquire of the last decision was granted. Returns whether that took control back
        from the assistance (the operator asked for it)."""
        took_back = self._watch is not None and self._watch.armed
        self.drove()
        return took_back

    def answer_owner(self, holder: str, accepted_by: str | None) -> None:
        """The answer to :attr:`Action.ASK_OWNER`: the client that accepted ``holder``'s running
        assistance, or ``None`` (no answer, or none running). Asked once per holder."""
        self._owner_check = (holder, accepted_by in self.principals)

    def decide(
        self, sample: StylusSample, controller: str | None, now: float, gesture: Gesture = "motion"
    ) -> Decision:
        """What to do on a valid stylus ``sample`` while this operator does not hold the lease.

        Args:
            sample: The stylus sample of this tick.
            controller: The latest state's lease holder, ``""`` for none, ``None`` before the
                first state.
            now: The time, seconds (any monotonic clock, the same on every call).
            gesture: The device's take-over gesture, ``"motion"`` or ``"press"``.
        """
        if self._watch is None:
            self._watch = _Watch()
        w = self._watch
        if controller is not None and not controller:  # nobody holds the lease
            if w.armed:  # cancelled: the assistance gave the lease back since our last try
                return self._attempt(w, now, cancel=False)
            if w.free_pos is None:
                w.free_pos = np.asarray(sample.pos, float).copy()
            elif sample.enabled and _moved(sample, w.free_pos) > self.takeover_m:
                return self._attempt(w, now, cancel=False)  # the stylus moves: drive
            return _NOTHING
        w.free_pos = None
        holder = self._assistance_holder(controller)
        mine = self._is_mine(holder) if holder else False
        if mine is None:
            return Decision(Action.ASK_OWNER, holder)
        if not mine:
            w.reset()  # an operator drives, or the assistance is another operator's
            return _NOTHING
        if holder != w.assist_holder:
            w.reset(holder, sample)  # the assistance started (or a new one): count from here
            return _NOTHING
        if not w.armed:
            w.armed = self._asks_for_control(sample, w, gesture)
        return self._attempt(w, now, cancel=True) if w.armed else _NOTHING

    def _attempt(self, w: _Watch, now: float, cancel: bool) -> Decision:
        if now - w.last_try < self.retry_s:
            return _NOTHING
        w.last_try = now
        return Decision(Action.CANCEL_AND_ACQUIRE if cancel else Action.ACQUIRE)

    def _assistance_holder(self, controller: str | None) -> str:
        """The lease holder if it is the assistance (seen in mode ``assist``), else ``""``."""
        if not controller or controller == self.client_id:
            return ""
        return controller if self._roles.get(controller) == "assist" else ""

    def _is_mine(self, holder: str) -> bool | None:
        """Whether the assistance ``holder`` took over from this operator (``None``: ask)."""
        if self._last_operator is not None:
            return self._last_operator == self.client_id
        if self._owner_check is None or self._owner_check[0] != holder:
            return None
        return self._owner_check[1]

    def _asks_for_control(self, sample: StylusSample, w: _Watch, gesture: Gesture) -> bool:
        """The take-over gesture, since the assistance started."""
        if gesture == "press":
            if not sample.enabled:
                w.released = True
            return sample.enabled and w.released  # a fresh press of the enable button
        assert w.pos is not None
        return sample.enabled and _moved(sample, w.pos) > self.takeover_m


def _moved(sample: StylusSample, ref: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(sample.pos, float) - ref))
