"""The progress line of a long job: run k/N and the time left, on one line that log records do
not break (they go above it); a line every ``every`` steps where there is no terminal."""

from __future__ import annotations

import doctest
import io
import logging
import re

import pytest

import telesdm.progress
from telesdm.progress import ProgressLine


def _screen(raw: str) -> list[str]:
    """What a terminal shows for ``raw``: ``\\r`` + clear-line rewrites the current line."""
    lines = [""]
    for part in re.split(r"(\n|\r\x1b\[K)", raw):
        if part == "\n":
            lines.append("")
        elif part == "\r\x1b[K":
            lines[-1] = ""
        else:
            lines[-1] += part
    return lines


def test_log_records_go_above_the_line_and_never_break_it() -> None:
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    old_level = root.level
    root.setLevel(logging.INFO)
    try:
        with ProgressLine(200, done=10, what="recording run", stream=stream, tty=True) as bar:
            bar.update(11, "top_object A · 11 ok")
            logging.getLogger("telesdm.server").info("health: mode=teleop")
            bar.update(12, "top_object A · 12 ok")
            assert _screen(stream.getvalue())[-1].startswith("recording run 12/200 · top_object A")
        logging.getLogger("telesdm.server").info("after")  # the handler is as it was
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
    screen = _screen(stream.getvalue())
    assert screen[0] == "INFO health: mode=teleop"  # the record, whole, above the line
    assert re.fullmatch(
        r"recording run 12/200 · top_object A · 12 ok · \d+:\d\d spent · ~\d+:\d\d left", screen[1]
    ), screen
    assert screen[2:] == ["INFO after", ""]


def test_without_a_terminal_a_line_every_ten_steps(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="telesdm.progress")
    stream = io.StringIO()
    with ProgressLine(25, what="recording run", stream=stream, tty=False) as bar:
        for k in range(1, 26):
            bar.update(k)
    assert stream.getvalue() == ""
    lines = [r.getMessage() for r in caplog.records]
    assert [m.split(" · ")[0] for m in lines] == [
        "recording run 10/25",
        "recording run 20/25",
        "recording run 25/25",
    ]
    assert lines[0].endswith("left") and "spent" in lines[0]


def test_docstring_examples_run() -> None:
    failures, tests = doctest.testmod(telesdm.progress)
    assert tests > 0 and failures == 0
