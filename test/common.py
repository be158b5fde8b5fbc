"""Paths the tests share: the repository's own data, never anything outside the tree."""

from __future__ import annotations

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
_DOMAIN_BASE: int | None = None


def ros_domain(offset: int) -> int:
    """A private ROS domain for one test module: ``ROS_DOMAIN_ID`` (the test command's, see
    scripts/test.sh; default derived from the process id) plus ``offset`` (0..4, one per
    ROS test module), always within 0..101."""
    global _DOMAIN_BASE
    if not 0 <= offset <= 4:
        raise ValueError(f"offset {offset} is not in 0..4")
    if _DOMAIN_BASE is not None:  # read once: test modules set ROS_DOMAIN_ID for their children
        return _DOMAIN_BASE + offset
    import os

    try:
        base = int(os.environ.get("ROS_DOMAIN_ID", ""))
    except ValueError:
        base = -1
    if not 0 <= base <= MAX_SAFE_DOMAIN_ID - 4:
        base = 10 + os.getpid() % (MAX_SAFE_DOMAIN_ID - 4 - 10 + 1)  # 10..97
    _DOMAIN_BASE = base
    return base + offset
