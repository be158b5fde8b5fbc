"""The node processes' console entry points: the C heap set up before any thread starts.

``path_coordinator`` and ``path_coordinator_lifecycle`` (setup.py) start here, not in
:mod:`.node`: importing the node starts threads (numpy's OpenBLAS, rclpy's), each of
which would make a malloc arena of its own before :func:`.process.run_node` could limit
them (ros/heap.py). Limited here first, the soak's growth after its first 100 of 1000
cycles was +6.9 and +9.6 MiB (+5.5 with ``MALLOC_ARENA_MAX=1`` in the environment),
against +10.0 to +13.9 MiB limited in ``run_node``.
"""

from __future__ import annotations

from .heap import limit_arenas


def path_coordinator() -> int:
    """``path_coordinator`` (``ros2 run pathcoord_ros path_coordinator``): :func:`.node.main`."""
    limit_arenas(1)
    from .node import main

    return main()


def path_coordinator_lifecycle() -> int:
    """``path_coordinator_lifecycle``: :func:`.lifecycle.main`."""
    limit_arenas(1)
    from .lifecycle import main

    return main()
