"""``telesdm demo``'s headless output and start-up order, without running the demo."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from telesdm.commands import demo, watch
from telesdm.protocol.bus import BusConfig
from tests.support import free_port

CLASSES = ["top_object", "bottom_object", "left_object", "right_object", "front_object"]


def _est(proba: list[float], **flags: bool) -> SimpleNamespace:
    """An estimate as the service publishes it: no label while no task leads by 0.01."""
    p = np.asarray(proba)
    top, second = np.sort(p)[::-1][:2]
    return SimpleNamespace(
        classes=CLASSES,
        proba=p,
        label=CLASSES[int(np.argmax(p))] if top - second >= 0.01 else "",
        confidence=float(p.max()),
        progress=0.0,
        decided=flags.get("decided", False),
        offer=flags.get("offer", False),
        unknown=flags.get("unknown", False),
        trajectory="ab12-1",
        keyframes=0,
        reason="" if flags.get("decided", False) else "threshold",
    )


def test_the_printer_names_no_task_while_all_are_equally_likely(
    capsys: pytest.CaptureFixture[str],
) -> None:
    printer = watch.EstimatePrinter(t0=0.0)
    printer(_est([0.2] * 5))
    printer(_est([0.205, 0.2, 0.2, 0.2, 0.195]))  # still nothing known: not printed again
    printer(_est([0.1, 0.6, 0.1, 0.1, 0.1]))
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    assert lines[0].split("]", 1)[1].split()[0] == "-" and "conf 0.20" in lines[0]
    assert lines[1].split("]", 1)[1].split()[0] == "bottom_object"


def test_the_memory_is_ready_before_the_real_time_server_starts(
    tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first run records and trains with the cores to itself: no real-time server yet."""
    order: list[str] = []

    class Server:
        def __init__(self, *a: object) -> None:
            pass

        def check_bus(self) -> None:  # no other server for the robot: nothing to refuse
            pass

        def start(self) -> None:
            order.append("server")

        def stop(self) -> None:
            pass

    def load_memory(self: object) -> None:
        order.append("memory")
        raise KeyboardInterrupt  # stop there, as Ctrl-C during the recording would

    monkeypatch.setattr(demo, "RobotServer", Server)
    monkeypatch.setattr(demo.IntentService, "load_memory", load_memory)
    bus = BusConfig(listen=(f"tcp/127.0.0.1:{free_port()}",))
    cfg = demo.DemoConfig(memory=tmp_path / "m.tsdm", bus=bus)
    with pytest.raises(KeyboardInterrupt):
        demo.main(cfg)
    assert order == ["memory"]
