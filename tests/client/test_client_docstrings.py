"""The examples in the client's docstrings run and print what they say."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import telesdm.client.devices
import telesdm.client.devices.haptic
import telesdm.client.devices.operators
import telesdm.client.rate_loop
import telesdm.client.reconnect
import telesdm.client.stats
import telesdm.client.takeover
import telesdm.client.viewer_panel
import telesdm.client.viewer_scene


@pytest.mark.parametrize(
    "module",
    [
        telesdm.client.devices,
        telesdm.client.devices.haptic,
        telesdm.client.devices.operators,
        telesdm.client.rate_loop,
        telesdm.client.reconnect,
        telesdm.client.stats,
        telesdm.client.takeover,
        telesdm.client.viewer_panel,
        telesdm.client.viewer_scene,
    ],
    ids=lambda m: m.__name__,
)
def test_docstring_examples_run(module: object) -> None:
    failures, tests = doctest.testmod(module, extraglobs={"np": np})  # type: ignore[arg-type]
    assert tests > 0 and failures == 0
