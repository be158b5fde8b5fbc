"""Fixtures shared by the test modules."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest


@pytest.fixture
def ros_factory() -> Iterator[Callable[..., Any]]:
    """``ros_factory(**overrides)``: an in-process NodeHarness with the node under test
    started (``node=False``: not yet); every harness made is closed after the test."""
    from node_harness import harness_factory

    yield from harness_factory()
