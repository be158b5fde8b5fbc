"""Exact clearance (core.world.clearance): segment-to-piece distances, legs tightened
against the true rounded obstacles where the growth's corner bevels keep them away."""

from __future__ import annotations

import fcl
import numpy as np

from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.coordinator.verify import Verifier, _SegmentPool, fcl_convex
from pathcoord_ros.core.legs.leg import all_pairs
from pathcoord_ros.core.world.clearance import TIGHT, ExactPieces
from pathcoord_ros.core.world.geometry import ConvexPolyhedron, fibonacci_directions
from pathcoord_ros.core.world.world import World, forget_grown_worlds, grown_world


def _random_pieces(rng: np.random.Generator, n: int) -> list[ConvexPolyhedron]:
    out = []
    for k in range(n):
        c = rng.uniform(-2, 2, 3)
        if k % 2:
            s = rng.uniform(0.05, 1.0, 3)
            out.append(ConvexPolyhedron.box(c - s / 2, c + s / 2, f"box{k}"))
        else:
            out.append(ConvexPolyhedron.from_points(c + rng.normal(size=(12, 3)) * rng.uniform(0.1, 0.8), f"rock{k}"))
    return out


def test_segment_piece_distances_match_fcl():
    rng = np.random.default_rng(3)
    pieces = _random_pieces(rng, 8)
    ex = ExactPieces(pieces, 1.0)
    pool = _SegmentPool()
    req = fcl.DistanceRequest()
    objs = [fcl.CollisionObject(fcl_convex(p), fcl.Transform()) for p in pieces]
    checked = 0
    for _ in range(60):
        p, q = rng.uniform(-4, 4, 3), rng.uniform(-4, 4, 3)
        if _ % 10 == 0:
            q = p.copy()                                           # a point
        si, pj, d, cs, cq = ex.contacts(np.vstack([p, q]), 100.0)
        assert len(d) == len(pieces)
        for j, dist, a, b in zip(pj, d, cs, cq):
            ref = min(fcl.distance(s, objs[j], req, fcl.DistanceResult()) for s in pool.place(p, q))
            if ref > 1e-9:
                assert abs(dist - ref) <= 1e-6 * max(1.0, ref), (j, dist, ref)
                assert abs(np.linalg.norm(a - b) - dist) <= 1e-9          # the closest points realise it
                assert pieces[j].signed_distance_lower_bound(b) <= 1e-9   # ... on the piece
                checked += 1
            else:
                assert dist <= 1e-9                                       # meets the piece
    assert checked > 200


def _pebbles() -> tuple[list[ConvexPolyhedron], np.ndarray]:
    """Small boxes whose growth is nearly all corner bevels, and points around them."""
    obs = [ConvexPolyhedron.box([0, 0, 0], [0.05, 0.05, 0.05], "pebble"),
           ConvexPolyhedron.box([1.2, 0.3, -0.2], [1.3, 0.45, -0.1], "grit"),
           ConvexPolyhedron.box([3, 0, 0], [4, 1, 1], "crate")]
    pts = np.array([[-1.0, -0.9, -0.8], [1.0, 0.95, 0.9], [2.2, -0.6, 1.7], [4.8, 1.7, -0.6], [2.4, 1.0, -0.9]])
    return obs, pts


def _finely_grown(o: ConvexPolyhedron, r: float, n: int = 400) -> ConvexPolyhedron:
    """The growth by tangent planes in n spread directions (within ~1 % everywhere)."""
    m = np.vstack([o.normals, fibonacci_directions(n)])
    return ConvexPolyhedron.from_halfspaces(m, o.support(m) + r, o.name, o.centroid)


def test_tightened_legs_keep_the_radius_exactly_where_they_touch():
    obs, pts = _pebbles()
    r = 0.5
    forget_grown_worlds()
    coarse = all_pairs(grown_world(obs, r), pts, Params({"pairwise.exact_clearance": False}))
    forget_grown_worlds()
    res = all_pairs(grown_world(obs, r), pts, Params())
    ex = ExactPieces(obs, r)
    tightened = 0
    for key, path in res.paths.items():
        c = ex.clearances(path)
        assert c.min() >= r * (1 - 1e-9), key                      # never inside the true sum
        if len(path) > 2:
            held = np.minimum(c[:-1], c[1:])                       # what holds each bend
            assert held.max() <= TIGHT * r, (key, held.max() / r)
        assert res.lengths[key] <= coarse.lengths[key] * (1 + 1e-12)
        tightened += res.lengths[key] < coarse.lengths[key] * (1 - 1e-6)
    assert tightened >= 1                                          # the pebble's corner bevels were leaned on
    # no longer than the legs among pieces grown within ~1 % everywhere (400 directions)
    fine = all_pairs(World([_finely_grown(o, r) for o in obs]), pts, Params({"pairwise.exact_clearance": False}))
    iu = np.triu_indices(len(pts), 1)
    assert np.all(res.lengths[iu] <= fine.lengths[iu] * (1 + 1e-3)), res.lengths[iu] / fine.lengths[iu]
    # the verifier agrees (fcl, against the original pieces)
    assert Verifier(obs, clearance=r).verify_paths(res.paths) == []


def test_no_radius_no_tightening():
    obs, pts = _pebbles()
    ex = ExactPieces(obs, 0.0)
    path = np.array([[-1.0, -0.9, -0.8], [0.0, 0.0, 0.06], [1.0, 0.95, 0.9]])
    assert ex.tighten(path) is None
    # a path that is not clear to begin with is left alone
    assert ExactPieces(obs, 0.5).tighten(path) is None
