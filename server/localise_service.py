"""The room localiser on the Zenoh bus (``telesdm localise``, thesis Sect. 8.2).

:class:`LocaliseService` holds a fitted :class:`~telesdm.mobile.localisation.MultiSDMLocaliser`,
pairs each :class:`~telesdm.protocol.mobile.LaserScan` with the
:class:`~telesdm.protocol.mobile.EdgeSlices` of the same ``seq``, reads all the rooms' SDMs
with the crossmodal cue and publishes a :class:`~telesdm.protocol.mobile.RoomBelief` (Eq. 8.5).
The crossmodal reading is the file's rule: the evidence rule of ``telesdm eval localisation``
(the laser and vision cues' errors weighted by their leave-one-day-out reliability), or the
weighted crossmodal vector (Eq. 8.4) of a version-1 file. Its callbacks only decode and hand
over; one worker thread reads the memories, always the newest pair (older ones are dropped
and counted). :func:`trained_rooms` loads, or trains and writes, the localiser file.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from telesdm.errors import ConfigError
from telesdm.mobile.cues import Cue, belief
from telesdm.mobile.layout import ROOMS
from telesdm.mobile.localisation import MultiSDMLocaliser
from telesdm.mobile.localiser_file import (
    TrainedRooms,
    load_localiser,
    save_localiser,
    train_rooms,
)
from telesdm.mobile.visits import Sensing, crossmodal_vector
from telesdm.mobile.world import OfficeWorld
from telesdm.protocol import Headers, decode, encode
from telesdm.protocol.bus import DEFAULT_ENDPOINT, BusScope, new_client_id, zenoh
from telesdm.protocol.mobile import EdgeSlices, LaserScan, MobileKeys, RoomBelief
from telesdm.server.mobile_config import LocaliseConfig

__all__ = ["LocaliseService", "belief_message", "trained_rooms"]

log = logging.getLogger(__name__)

PENDING = 8
"""Unpaired scans or edge slices kept (by ``seq``) while their partner is on its way."""


def trained_rooms(cfg: LocaliseConfig, sensing: Sensing) -> TrainedRooms:
    """Load ``cfg.localiser``, or train in the office (and write the file if one is named).

    Raises:
        CorruptMemoryFile: The file exists but is not a whole room localiser (named).
        ConfigError: A room of ``cfg.rooms`` is not in the office.
    """
    path = None if cfg.localiser is None else Path(cfg.localiser).expanduser()
    if path is not None and path.exists() and not cfg.retrain:
        trained = load_localiser(path, sensing)
        log.info(
            "room localiser of %s loaded from %s (crossmodal rule %s)",
            trained.rooms,
            path,
            trained.combine,
        )
        if trained.combine != cfg.combine:
            log.warning(
                "%s reads crossmodal with the %s rule, not --combine %s (which applies when "
                "training: --retrain)",
                path,
                trained.combine,
                cfg.combine,
            )
        return trained
    by_name = {r.name: r for r in ROOMS}
    for name in cfg.rooms:
        if name not in by_name:
            raise ConfigError("rooms", name, f"not a room; have {sorted(by_name)}")
    rooms = [by_name[n] for n in cfg.rooms] if cfg.rooms else list(ROOMS)
    with OfficeWorld(seed=cfg.office_seed) as world:
        trained = train_rooms(
            world,
            sensing,
            rooms,
            days=cfg.train_days or None,
            vision_weight=cfg.vision_weight,
            radius=cfg.radius,
            combine=cfg.combine,
        )
    log.info(
        "room localiser trained on %d visits of %d rooms (crossmodal rule %s)",
        len(trained.y),
        len(rooms),
        trained.combine,
    )
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_localiser(path, trained)
        log.info("room localiser written to %s", path)
    return trained


def belief_message(
    localiser: MultiSDMLocaliser,
    sensing: Sensing,
    scan: LaserScan,
    edges: EdgeSlices,
    headers: Headers,
    cue: Cue = "crossmodal",
) -> RoomBelief:
    """The room belief of one capture (its scan and its edge slices).

    The crossmodal cue is read with ``localiser.combine``: with ``"evidence"`` theta is
    :meth:`~telesdm.mobile.localisation.MultiSDMLocaliser.crossmodal_theta` (the two partial
    cues' errors, weighted), else the error of the weighted crossmodal vector.
    """
    x = crossmodal_vector(sensing, scan.ranges, scan.heading_deg, edges.counts)
    if cue == "crossmodal" and localiser.combine == "evidence":
        theta = localiser.crossmodal_theta(x)[0]
    else:
        theta = localiser.theta(x, cue)[0]  # (n_rooms,); inf: an SDM recalled nothing
    theta = np.minimum(theta, np.finfo(np.float32).max / (4 * len(theta)))
    order = np.argsort(theta, kind="stable")
    best = float(theta[order[0]])
    second = float(theta[order[1]]) if len(theta) > 1 else best
    confidence = 1.0 - best / second if second > 0 else 0.0
    return RoomBelief(
        **headers.next(),
        scan_seq=scan.seq,
        rooms=[str(c) for c in localiser.classes_],
        belief=belief(theta).astype(np.float32),
        theta=theta.astype(np.float32),
        best=str(localiser.classes_[order[0]]),
        confidence=min(max(confidence, 0.0), 1.0),
        cue=str(cue),
    )


class LocaliseService:
    """The localiser's process: subscribes to scans and edge slices, publishes beliefs.

    Args:
        cfg: Settings.
        trained: The localiser's visits (default: :func:`trained_rooms` of ``cfg``).
        session: An open session to use (left open on :meth:`stop`); ``None`` opens one from
            ``cfg.bus`` (connecting to ``tcp/127.0.0.1:7447`` without endpoints).
    """

    def __init__(
        self,
        cfg: LocaliseConfig,
        trained: TrainedRooms | None = None,
        session: zenoh.Session | None = None,
    ) -> None:
        self.cfg = cfg
        self.keys = MobileKeys(cfg.bus.robot)
        self.ident = new_client_id("localise")
        self.sensing = Sensing()
        self.trained = trained if trained is not None else trained_rooms(cfg, self.sensing)
        self.localiser = self.trained.localiser(self.sensing)
        self.headers = Headers(cfg.bus.robot)
        self.published = 0
        self.dropped = 0
        self.refused = 0
        self._lock = threading.Lock()
        self._scans: dict[int, LaserScan] = {}
        self._edges: dict[int, EdgeSlices] = {}
        self._ready: tuple[LaserScan, EdgeSlices] | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._bus = BusScope(session)
        self._pub: Any = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> LocaliseService:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def start(self) -> LocaliseService:
        """Declare the subscribers, the belief publisher and the token; start the worker."""
        if self._thread is not None:
            return self
        s, k = self._bus.open(self.cfg.bus.or_default(connect=(DEFAULT_ENDPOINT,))), self.keys
        self._pub = s.declare_publisher(k.belief)
        self._bus.add(
            self._pub,
            s.declare_subscriber(k.scan, self._on_scan),
            s.declare_subscriber(k.edges, self._on_edges),
            s.liveliness().declare_token(k.alive("localise", self.ident)),
        )
        self._stop.clear()
        self._thread = threading.Thread(target=self._work, name="localise", daemon=True)
        self._thread.start()
        log.info(
            "room localiser %s up: robot=%s, %d rooms, cue %s (crossmodal rule %s)",
            self.ident,
            self.cfg.bus.robot,
            len(self.trained.rooms),
            self.cfg.cue,
            self.localiser.combine,
        )
        return self

    def serve_forever(self) -> None:
        """Start (if needed) and block until :meth:`request_stop`."""
        self.start()
        while not self._stop.wait(0.2):
            pass

    def request_stop(self) -> None:
        """Ask :meth:`serve_forever` to return (safe from a signal handler)."""
        self._stop.set()
        self._wake.set()

    def stop(self) -> None:
        """Stop the worker, undeclare everything, close the session if it is ours."""
        self.request_stop()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._bus.close()
        log.info(
            "room localiser %s stopped: %d beliefs, %d captures dropped, %d refused",
            self.ident,
            self.published,
            self.dropped,
            self.refused,
        )

    # -- callbacks (Zenoh threads): decode, pair, hand over -----------------------------------
    def _on_scan(self, sample: zenoh.Sample) -> None:
        self._take(sample, LaserScan)

    def _on_edges(self, sample: zenoh.Sample) -> None:
        self._take(sample, EdgeSlices)

    def _take(self, sample: zenoh.Sample, cls: type[LaserScan] | type[EdgeSlices]) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), cls)
        except Exception as exc:  # a callback must never die silently
            self.refused += 1
            log.warning("refused a %s: %s", cls.TYPE, exc)
            return
        with self._lock:
            mine, other = (
                (self._scans, self._edges)
                if isinstance(msg, LaserScan)
                else (self._edges, self._scans)
            )
            partner = other.pop(msg.seq, None)
            if partner is None:
                mine[msg.seq] = msg  # type: ignore[assignment]
                for old in sorted(mine)[:-PENDING]:
                    del mine[old]
                return
            pair = (msg, partner) if isinstance(msg, LaserScan) else (partner, msg)
            if self._ready is not None:
                self.dropped += 1
            self._ready = pair  # type: ignore[assignment]
        self._wake.set()

    def _work(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            with self._lock:
                pair, self._ready = self._ready, None
            if pair is None:
                continue
            try:
                msg = belief_message(
                    self.localiser, self.sensing, *pair, self.headers, self.cfg.cue
                )
                self._pub.put(encode(msg))
                self.published += 1
            except Exception:
                log.exception("localisation of scan %d failed", pair[0].seq)
