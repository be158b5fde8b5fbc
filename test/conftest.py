"""Fixtures shared by the test modules, and test-session settings: the mesh-piece cache
(core/mesh.py) goes to a temporary directory, never into the user's own cache; ROS runs on
a domain of this run's own (common.ros_domain: handed out by domain_coordinator, never one
another run or process holds) with no discovery beyond this process for the in-process
node tests (common.IN_PROCESS_DISCOVERY); the tests that start the node as a process give
it and their own client Context LOCALHOST discovery (common.process_env, init_context)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from common import FOREIGN_DISCOVERY_VARS, IN_PROCESS_DISCOVERY, ros_domain

os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="pathcoord-test-cache-")
# Whatever domain and discovery the user's shell has (a robot's), the tests use their own.
os.environ["ROS_DOMAIN_ID"] = str(ros_domain(0))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = IN_PROCESS_DISCOVERY
for _name in FOREIGN_DISCOVERY_VARS:
    os.environ.pop(_name, None)


@pytest.fixture
def ros_factory() -> Iterator[Callable[..., Any]]:
    """``ros_factory(**overrides)``: an in-process NodeHarness with the node under test
    started (``node=False``: not yet); every harness made is closed after the test."""
    from node_harness import harness_factory

    yield from harness_factory()
