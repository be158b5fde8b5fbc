"""Loading the compiled kernels before the first plan.

The hot path (RCA, the segment tests, the seeding graph's link test, the TSP's local
search) is compiled by numba and cached on disk beside the sources (``cache=True``;
``scripts/venv.sh`` compiles it once). A fresh process still has to *load* each compiled
function from that cache on its first call: some 10 ms per kernel, about 40 ms for the
first leg of a process. That is start-up work, like importing an extension module, not
the cost of a leg; a long-lived caller (the node, a benchmark, a script planning many
times) pays it once. :func:`load_kernels` pays it up front, on purpose, by planning one
tiny leg (the paper's box) and one tiny tour through the public functions, so that every
kernel a plan uses is loaded whatever module it lives in. The node calls it before it
says it is ready, and ``pathcoord plan`` before it plans (its JSON reports the time as
``timing.kernels``, apart from the plan's stages). When the disk cache is missing the
same call compiles the kernels (tens of seconds), which the first plan would otherwise do.
"""

from __future__ import annotations

import threading
import time

import numpy as np

__all__ = ["load_kernels"]

_lock = threading.Lock()
_loaded_in: float | None = None


def load_kernels() -> float:
    """Load (or compile) every compiled kernel of the core once per process.

    Returns the seconds this call spent: the first call's loading time, 0.0 afterwards.
    Thread-safe. An error raised while loading propagates (it is the error the first plan
    would have met); a later call then tries again."""
    global _loaded_in
    with _lock:
        if _loaded_in is not None:
            return 0.0
        t0 = time.perf_counter()
        from ..base.params import Params
        from ..legs.leg import all_pairs, plan_leg, prepare_scene
        from ..legs.mga import ResultStore
        from ..legs.rca import path_length, rca_batch, rca_sweep
        from ..legs.vgraph import VisibilityGraph
        from ..tour.hopfield import hopfield_run
        from ..tour.localsearch import warm_up
        from ..tour.tsp import solve_tsp
        from ..world.geometry import ConvexPolyhedron
        from ..world.world import World
        from .lazy import lower_bounds, one_bend_lengths, visibility

        world = World([ConvexPolyhedron.box([2.5, 1.0, 0.0], [4.0, 3.0, 2.0], "warm_up_box")])
        leg = np.array([[3.0, 0.5, 0.5], [3.5, 4.0, 3.0]])
        # the paper's worked example: a blocked leg (seeding graph, MGA, RCA, segment tests)
        plan_leg(prepare_scene(world), leg[0], leg[1], Params())
        # the kernels' other entry points (plain RCA, sweeps, lengths, link tests)
        a, b = np.zeros((2, 3, 3)), np.ones((2, 3, 3))
        for acc in (True, False):
            rca_batch([0, 0, 0], [1, 1, 1], a, b, accelerate=acc)
        rca_sweep([0, 0, 0], [1, 1, 1], a, b, np.full((2, 3), 0.5))
        path_length([0, 0, 0], [1, 1, 1], a, b, np.full((2, 3), 0.5))
        P, Q = np.array([[2.0, 2.0, -1.0]]), np.array([[2.0, 2.0, 3.0]])
        world.segments_blocked(P, Q)
        world.segments_blocked_by(P, Q)
        # two overlapping boxes: the edges' cuts by other obstacles (spatial.pair_intervals)
        World([ConvexPolyhedron.box([0.0, 0.0, 0.0], [2.0, 2.0, 2.0], "warm_up_a"),
               ConvexPolyhedron.box([1.0, 1.0, 1.0], [3.0, 3.0, 3.0], "warm_up_b")])
        VisibilityGraph(world, np.vstack([P, Q]), 1)
        # the same leg among others (the batch path a plan of many legs takes)
        all_pairs(world, np.vstack([leg, [[2.0, 2.0, -1.0]]]), Params())
        # the MGA's result store past its first table (the rehash)
        n = 600
        keys = (np.arange(n) % 256).astype(np.uint8)[:, None]
        nb, uid, rows = np.ones(n, np.int64), np.arange(n, dtype=np.int64) // 256, np.arange(n, dtype=np.int64)
        store = ResultStore()
        store.add(keys, nb, uid, rows, np.ones(n), np.zeros(n, np.int64), np.zeros(0), np.zeros(0, np.int64),
                  np.zeros(n, np.int64))
        store.lookup(keys, nb, uid)
        four = np.array([[3.0, 0.5, 0.5], [3.5, 4.0, 3.0], [2.0, 2.0, -1.0], [2.0, 2.0, 3.0]])
        lower_bounds(world, four, visibility(world, four))      # the lazy search's bounds
        one_bend_lengths(P, Q, world.edge_a, world.edge_b)
        rng = np.random.default_rng(0)
        X = rng.random((12, 3))
        solve_tsp(np.linalg.norm(X[:, None] - X[None], axis=2), Params())
        hopfield_run(np.linalg.norm(X[:5, None] - X[None, :5], axis=2), steps=30, restarts=2)
        warm_up()
        # the checks against an original mesh (a tetrahedron): inside, and crossings
        from .verify import segment_triangle_params, winding_numbers

        tv = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        winding_numbers(tv, tf, np.full((1, 3), 0.2))
        segment_triangle_params(np.full(3, -1.0), np.full(3, 0.2), tv[tf])
        _loaded_in = time.perf_counter() - t0
        return _loaded_in
