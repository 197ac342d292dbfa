"""The examples in the protocol's docstrings run and show what they say."""

from __future__ import annotations

import doctest
import importlib

import pytest


@pytest.mark.parametrize(
    "name",
    [
        "telesdm.protocol.header",
        "telesdm.protocol.lease_key",
        "telesdm.protocol.messages",
        "telesdm.protocol.scene",
    ],
)
def test_docstring_examples_run(name: str) -> None:
    failures, tests = doctest.testmod(importlib.import_module(name))
    assert tests > 0 and failures == 0
