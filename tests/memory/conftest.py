"""Fixtures of the memory tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(params=["missing", "file", "empty dir"])
def not_a_data_set(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A ``--data`` path that holds no data set: none there, a file, or an empty folder."""
    data = tmp_path / "typo"
    if request.param == "file":
        data.write_text("x")
    elif request.param == "empty dir":
        data.mkdir()
    return data
