"""What the tests share: the repository's own data (never anything outside the tree), and
the ROS set-up of the node tests (domains no other run shares, discovery kept in the process)."""

from __future__ import annotations

import atexit
import contextlib
import itertools
import os
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Example scenes with their best-known pairwise lengths (``*.ref.json``).
SCENES = REPO / "data" / "scenes"
#: TSPLIB instances with their optimal tours.
TSPLIB = REPO / "data" / "tsplib"



def load_reference(name: str, package: str = "bench.reference"):
    """The pre-compilation numpy implementation ``bench/reference/<name>.py`` (kept to
    measure the compiled kernels against, in the benches and in the agreement tests), or
    another module of the repository's ``bench`` tree (``package="bench"``)."""
    import importlib
    import sys

    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    return importlib.import_module(f"{package}.{name}")
#: The ROS domain IDs the ROS documentation calls safe on Linux: 0..101 (higher ones put
#: their discovery ports into the ephemeral port range, where they can clash at random).
MAX_SAFE_DOMAIN_ID = 101
#: Seconds a freshly installed copy of the package (an ament prefix, a colcon workspace) may
#: take to say it is ready: numba caches compiled kernels per source path, so the copy's
#: first start compiles them all (93 s on an idle 2-core machine, minutes when it is shared).
FRESH_INSTALL_START = 900.0
#: Automatic discovery of the in-process node tests: none beyond the process. All nodes of
#: one rclpy Context (one DDS participant) still see each other; nothing in another process
#: (or another Context) sees them or is seen (test/test_ros_isolation.py shows both).
IN_PROCESS_DISCOVERY = "OFF"
#: Automatic discovery of the tests that run the node as a process: this machine only.
PROCESS_DISCOVERY = "LOCALHOST"
#: Variables of the user's shell that would reach beyond the test's own domain.
FOREIGN_DISCOVERY_VARS = ("ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER", "ROS_LOCALHOST_ONLY")
_DOMAINS: dict[int, int] = {}
_HELD = contextlib.ExitStack()
atexit.register(_HELD.close)
_ENV_LOCK = threading.Lock()


def domains_in_use() -> set[int]:
    """ROS domains some process on this machine is on: a UDP port of the domain's range
    (7400 + 250 x domain .. + 249: discovery and participant ports) is bound. Catches
    processes that take no lock (another checkout's tests, a robot stack, a stray node)."""
    used: set[int] = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            port = int(line.split()[1].rsplit(":", 1)[1], 16)
            if 7400 <= port < 7400 + 250 * (MAX_SAFE_DOMAIN_ID + 1):
                used.add((port - 7400) // 250)
    return used


def ros_domain(offset: int) -> int:
    """A ROS domain of this test process's own for one test module (``offset`` 0..4 names
    the module; the same offset gives the same domain). Handed out by ``domain_coordinator``
    (what launch_testing uses: a port lock held while this process lives, so that two test
    runs at once never share a domain), skipping domains another process is on already
    (:func:`domains_in_use`); within 1..100."""
    if not 0 <= offset <= 4:
        raise ValueError(f"offset {offset} is not in 0..4")
    if offset not in _DOMAINS:
        from domain_coordinator import domain_id

        busy = domains_in_use() | set(_DOMAINS.values())
        free = itertools.cycle([d for d in range(1, 101) if d not in busy] or [1])
        _DOMAINS[offset] = _HELD.enter_context(domain_id(lambda: next(free)))
    return _DOMAINS[offset]


def init_context(domain: int, discovery: str = IN_PROCESS_DISCOVERY, args: list[str] | None = None):
    """A new initialised rclpy Context on ``domain`` with automatic discovery ``discovery``
    (OFF / LOCALHOST / SUBNET). rcl reads ROS_AUTOMATIC_DISCOVERY_RANGE when a Context is
    initialised and rclpy has no option for it, so it is set for that moment."""
    import rclpy

    ctx = rclpy.Context()
    with _ENV_LOCK:
        before = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
        try:
            rclpy.init(context=ctx, domain_id=domain, args=args)
        finally:
            if before is None:
                del os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
            else:
                os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = before
    return ctx


def process_env(domain: int, **extra: str) -> dict[str, str]:
    """The environment of a child process that runs ROS nodes: this one's, on ``domain``,
    discovering on this machine only (:data:`PROCESS_DISCOVERY`), unbuffered output."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE=PROCESS_DISCOVERY,
               PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
    env.update(extra)
    return env
