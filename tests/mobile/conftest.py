"""Fixtures of the mobile-base tests: the office floor, the LIZARD arena (one each per module)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from telesdm.mobile.arena import Arena
from telesdm.mobile.world import OfficeWorld


@pytest.fixture(scope="module")
def office() -> Iterator[OfficeWorld]:
    """The 18-room office floor of seed 0."""
    with OfficeWorld(seed=0) as world:
        yield world


@pytest.fixture(scope="module")
def arena() -> Iterator[Arena]:
    """LIZARD's testbed."""
    with Arena() as a:
        yield a
