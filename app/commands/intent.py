"""``telesdm intent``: the live intention service (thesis Sect. 7.4.4, Algorithm 3, Fig. 7.6).

Usage::

    telesdm intent --connect tcp/127.0.0.1:7447
    telesdm intent --memory ~/.cache/telesdm/intent/memory.tsdm --publish-hz 20

It follows the robot's state, publishes the estimate on ``telesdm/<robot>/intent``, offers to
complete a recognised task and completes it when accepted (``docs/intention.md``). Without a
memory it trains one from the data set, recording that first if there is none.
"""

from __future__ import annotations

from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.recording import record_dataset

__all__ = ["IntentConfig", "main"]


def main(cfg: IntentConfig) -> int:
    """Run the intention service until interrupted."""
    with IntentService(cfg, record=record_dataset) as svc:
        svc.serve_forever()
    return 0
