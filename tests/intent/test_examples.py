"""The examples in the intent package's docstrings run and print what they say."""

from __future__ import annotations

import doctest
from types import ModuleType

import pytest

from telesdm.intent import classifier, features, store


@pytest.mark.parametrize("module", [classifier, features, store], ids=lambda m: m.__name__)
def test_docstring_examples(module: ModuleType) -> None:
    failures, tests = doctest.testmod(module)
    assert tests > 0 and failures == 0
