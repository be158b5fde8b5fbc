"""Compile (or load from numba's cache) every compiled kernel of pathcoord_ros once.

Run by scripts/venv.sh after installing, so that the first plan, CLI call or node start
does not pay the compilation. Prints the time it took.
"""

from __future__ import annotations

import time

import numpy as np

from pathcoord_ros.core.geometry import ConvexPolyhedron
from pathcoord_ros.core.mga import ResultStore
from pathcoord_ros.core.pairwise import all_pairs
from pathcoord_ros.core.params import Params
from pathcoord_ros.core.rca import path_length, rca_batch, rca_sweep
from pathcoord_ros.core.vgraph import VisibilityGraph
from pathcoord_ros.core.world import World


def main() -> None:
    t = time.perf_counter()
    a, b = np.zeros((2, 3, 3)), np.ones((2, 3, 3))
    for acc in (True, False):
        rca_batch([0, 0, 0], [1, 1, 1], a, b, accelerate=acc)
    rca_sweep([0, 0, 0], [1, 1, 1], a, b, np.full((2, 3), 0.5))
    path_length([0, 0, 0], [1, 1, 1], a, b, np.full((2, 3), 0.5))
    w = World([ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "b")])
    P, Q = np.array([[-1.0, 0.5, 0.5]]), np.array([[2.0, 0.5, 0.5]])
    w.segments_blocked(P, Q)
    w.segments_blocked_by(P, Q)
    VisibilityGraph(w, np.vstack([P, Q]), 1)
    # one blocked leg: seeds (via paths, ellipse sums), the lockstep MGA's decoding and crossover
    all_pairs(w, np.vstack([P, Q]), Params({"vgraph.prepare_min_legs": 0}))
    # the MGA's result store past its first table (the rehash)
    n = 600
    keys = (np.arange(n) % 256).astype(np.uint8)[:, None]
    nb, uid, rows = np.ones(n, np.int64), np.arange(n, dtype=np.int64) // 256, np.arange(n, dtype=np.int64)
    store = ResultStore()
    store.add(keys, nb, uid, rows, np.ones(n), np.zeros(n, np.int64), np.zeros(0), np.zeros(0, np.int64),
              np.zeros(n, np.int64))
    assert (store.lookup(keys, nb, uid) == rows).all()
    print(f"pathcoord_ros kernels ready in {time.perf_counter() - t:.1f} s")


if __name__ == "__main__":
    main()
