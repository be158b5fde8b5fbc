"""Fixtures shared by the test modules, and test-session settings: the mesh-piece cache
(core/mesh.py) goes to a temporary directory, never into the user's own cache."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

import pytest

os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="pathcoord-test-cache-")


@pytest.fixture
def ros_factory() -> Iterator[Callable[..., Any]]:
    """``ros_factory(**overrides)``: an in-process NodeHarness with the node under test
    started (``node=False``: not yet); every harness made is closed after the test."""
    from node_harness import harness_factory

    yield from harness_factory()
