"""Learning while the service tracks: estimates keep flowing, the new memory is swapped in.

Learning many demonstrations (taught ones, confirmed completions) takes long; it must not hold
the lock the live path (state -> tracker -> estimate) needs, nor change the classifier that the
current trajectory's tracker reads.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from telesdm.experiments.synthetic import make_tasks
from telesdm.intent.classifier import MultiSDMClassifier
from telesdm.intent.config import IntentConfig
from telesdm.intent.service import IntentService
from telesdm.intent.store import load_classifier
from telesdm.protocol.bus import BusConfig, open_session
from telesdm.protocol.intent_link import IntentClient
from telesdm.server.config import ServerConfig
from telesdm.server.robot import RobotServer

MIN_HZ = 10.0  # what the issue asks of the estimate stream
MAX_GAP_S = 0.5  # no single silence longer than this on a quiet machine (publishing: 20 Hz)


def test_estimates_keep_flowing_while_the_service_learns(
    endpoint: str, tmp_path, synthetic_classifier: MultiSDMClassifier
) -> None:
    # A big batch with a new task: slow to learn (1.5-3 s here), and it adds a class.
    X, y = make_tasks(80, 6, 6, seed=1)
    server_bus, other = BusConfig(listen=(endpoint,)), BusConfig(connect=(endpoint,))
    svc_cfg = IntentConfig(bus=other, memory=tmp_path / "m.tsdm", demos=tmp_path / "demos")
    arrivals: list[tuple[float, int, int]] = []  # (time, len(classes), len(proba))
    with (
        RobotServer(ServerConfig(bus=server_bus, rate_hz=100.0)),  # states flow all along
        IntentService(svc_cfg, classifier=synthetic_classifier) as svc,
        open_session(other) as session,
        IntentClient(session) as intent,
    ):
        intent.on_estimate(
            lambda e: arrivals.append((time.monotonic(), len(e.classes), len(e.proba)))
        )
        deadline = time.monotonic() + 10.0
        while len(arrivals) < 5:
            assert time.monotonic() < deadline, "no estimates"
            time.sleep(0.05)
        done = threading.Event()
        span: list[float] = []

        def learn() -> None:
            t0 = time.monotonic()
            svc.learn(X, list(y))
            span.extend([t0, time.monotonic()])
            done.set()

        threading.Thread(target=learn, daemon=True).start()
        query_s = []
        while not done.wait(0.1):
            t = time.monotonic()
            assert intent.current(timeout_s=2.0) is not None
            query_s.append(time.monotonic() - t)
        t0, t1 = span
        during = [a for a in arrivals if t0 <= a[0] <= t1]
        times = np.array([t0] + [a[0] for a in during] + [t1])
        gaps = np.diff(times)
        # Holding the lock for the learn would stop the stream for all of it (> 1 s). A loaded
        # machine stretches both the learn and the scheduler's pauses, so a single silence may
        # reach MAX_GAP_S or half the learn, whichever is longer -- never all of it.
        assert t1 - t0 > 2 * MAX_GAP_S, "the learn was too quick to show anything"
        assert len(during) >= MIN_HZ * (t1 - t0) - 1, (len(during), t1 - t0)
        assert gaps.max() < max(MAX_GAP_S, 0.5 * (t1 - t0)), (gaps.max(), t1 - t0)
        assert max(query_s) < 0.5, query_s  # queries are answered meanwhile too
        # Every estimate is consistent: the current trajectory's tracker keeps its classes.
        assert all(nc == n_p == 5 for _, nc, n_p in arrivals)
        assert "task_5" in svc.clf.classes_  # swapped in for the next trajectory
    assert "task_5" not in synthetic_classifier.classes_  # the caller's classifier is left alone
    assert "task_5" in load_classifier(tmp_path / "m.tsdm").classes_  # and saved
