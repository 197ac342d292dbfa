"""``telesdm localise``: the room localiser of the mobile base (thesis Sect. 8.2, Eq. 8.5).

Usage::

    telesdm localise --robot base --connect tcp/127.0.0.1:7447
    telesdm localise --localiser ~/.cache/telesdm/rooms.tsdm    # loaded, or trained and written
    telesdm localise --train-only --localiser rooms.tsdm --rooms "Office 1" "Lab 1"
    telesdm localise --combine vector    # the weighted vector, not the evidence rule

It publishes a room belief per scan of ``telesdm server --scene office`` on
telesdm/<robot>/base/belief (docs/mobile.md), reading crossmodal with the evidence rule of
``telesdm eval localisation`` (a version-1 file: the vector rule); a corrupt localiser file is
refused by name.
"""

from __future__ import annotations

import logging
import signal
import threading
from typing import Any

from telesdm.mobile.visits import Sensing
from telesdm.server.localise_service import LocaliseService, trained_rooms
from telesdm.server.mobile_config import LocaliseConfig

__all__ = ["LocaliseConfig", "main"]

log = logging.getLogger(__name__)


def main(cfg: LocaliseConfig) -> int:
    """Run the localiser until SIGINT (130) or SIGTERM (0); ``--train-only``: train and exit."""
    trained = trained_rooms(cfg, Sensing())
    if cfg.train_only:
        return 0
    service = LocaliseService(cfg, trained)
    signals: list[int] = []
    saved: dict[int, Any] = {}

    def _on_signal(signum: int, frame: object) -> None:
        signals.append(signum)
        service.request_stop()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            saved[sig] = signal.signal(sig, _on_signal)
    try:
        with service:
            if not signals:
                service.serve_forever()
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)
    return 130 if signals and signals[0] == signal.SIGINT else 0
