"""Flat memory (issue 20, point 4): a plan's world, prepared scene and seeding graph are
freed by reference counting once nothing uses them, never left to the cyclic garbage
collector, whose full collections are rare in a process with the node's large heap (the
worlds of hundreds of plans were kept: the node grew 7-15 MiB per 100 plans)."""

from __future__ import annotations

import gc
import weakref

import numpy as np

from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.legs.leg import plan_leg, prepare_scene
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import GROWN_KEEP, forget_grown_worlds


def _scene(k: int):
    """A prepared scene of two boxes, the k-th, with a blocked leg planned on it (its
    scene nodes, their link memo and the leg's own seeding graph built)."""
    obs = [ConvexPolyhedron.box([k, 0, 0], [k + 1, 1, 1], f"a{k}"),
           ConvexPolyhedron.box([k + 2, 0, 0], [k + 3, 1, 1], f"b{k}")]
    ps = prepare_scene(obs)
    plan_leg(ps, np.array([k - 1.0, 0.5, 0.5]), np.array([k + 1.5, 0.5, 0.5]), Params())
    return ps


def test_a_world_leaving_the_table_is_freed_with_its_prepared_scene_at_once():
    forget_grown_worlds()
    gc.collect()
    gc.disable()  # what is freed below is freed by reference counting alone
    try:
        refs = []
        for k in range(GROWN_KEEP + 3):
            ps = _scene(10 * k)
            refs.append((weakref.ref(ps.world), weakref.ref(ps)))
            del ps  # (no assert on ps here: pytest's assert rewriting would keep a reference)
        gone, kept = refs[:3], refs[3:]
        assert all(w() is None and p() is None for w, p in gone)
        # the last GROWN_KEEP stay shared by content, with their scenes and graphs
        assert all(w() is not None and p() is not None for w, p in kept)
        again = _scene(10 * (GROWN_KEEP + 2))
        assert again is kept[-1][1]()
    finally:
        gc.enable()
        forget_grown_worlds()


def test_forgetting_the_table_frees_its_worlds_but_those_kept():
    forget_grown_worlds()
    gc.disable()
    try:
        a, b = _scene(0), _scene(10)
        wa, wb, pa = weakref.ref(a.world), weakref.ref(b.world), weakref.ref(a)
        keep = b.world
        assert b.built_nodes(Params()) is not None   # the leg was bent: its nodes and memo exist
        forget_grown_worlds([keep])
        del a, b
        assert wa() is None and pa() is None
        assert wb() is keep
        assert "prepared_scene" in keep.derived  # the kept world keeps its prepared scene
    finally:
        gc.enable()
        forget_grown_worlds()


_FRAGMENTED_HEAP = r"""
import sys, time
from pathcoord_ros.ros.heap import HeapTrimmer, limit_arenas

def rss_anon():
    with open("/proc/self/status") as f:
        return next(int(ln.split()[1]) for ln in f if ln.startswith("RssAnon")) / 1024

print("limited", limit_arenas(1))
blocks = [bytes(2000) for _ in range(60_000)]   # ~115 MiB of malloc'd blocks
keep = blocks[-1]                               # pins the top of the heap
del blocks                                      # freed, but inside the heap: kept resident
before = rss_anon()
t = HeapTrimmer()
t.request()
end = time.monotonic() + 10
while t.trims < 1 and time.monotonic() < end:
    time.sleep(0.01)
t.close()
print("trims", t.trims, "alive", t._thread.is_alive(), "freed_mib", before - rss_anon())
"""


def test_the_heap_trimmer_hands_freed_memory_back_after_a_plan():
    """The node's RSS crept up while its live heap stayed (issue 20, point 4; ros/heap.py):
    memory freed inside glibc's heap stays resident until ``malloc_trim``. In a process of
    its own: 115 MiB of small blocks freed below a live one; a trim requested from the
    HeapTrimmer returns them (on its own thread, which ends on close)."""
    import subprocess
    import sys

    from pathcoord_ros.ros.heap import HeapTrimmer

    if not HeapTrimmer().available:
        import pytest

        pytest.skip("not glibc: nothing to trim")
    out = subprocess.run([sys.executable, "-c", _FRAGMENTED_HEAP], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = dict(ln.split(" ", 1) for ln in out.stdout.splitlines())
    assert got["limited"] == "True"
    trims, alive, freed = got["trims"].split()[0], got["trims"].split()[2], float(got["trims"].split()[-1])
    assert trims == "1" and alive == "False"
    assert freed > 80, f"the trim returned only {freed:.1f} MiB of ~115 MiB freed"
