"""The obstacles of one plan, stacked for vectorised collision queries.

``World`` holds the (already grown) convex obstacles as flat arrays — all facets, all
true edges, all vertices with global ids — and answers batched questions: which of
many segments pass through the interior of an obstacle (exact Cyrus–Beck half-space
clipping), which points are inside. Touching is never a collision: a segment that runs
along a face or an edge, or ends on the surface, is free — the shortest paths of the
paper's Recursive Compensation Algorithm do exactly that.

Segment tests are compiled (:mod:`.spatial`): an AABB tree over the obstacles, built once
per World, and the exact clip per segment, each answer a pure function of the segment
(the same in any batch and in either direction, grazing segments included).

Seams (:mod:`.seams`): two obstacles that touch face to face leave a zero-width slit
between them. Per obstacle, a segment lying in it only touches each, but it runs inside
the union of the two, so by default it is BLOCKED. ``World(..., block_seams=False)``
lets it pass (what the reference solutions in data/scenes assume, e.g. gate.yaml pair
2-5). ``World.seams`` lists the touching facet pairs either way.

Grown worlds are shared by content (:func:`grown_world`): the same original shapes grown
by the same radius give the same World object among the last few built, so that what
other rooms derive from a world once (:meth:`World.derive`: the legs' prepared scene and
its seeding graph) serves every scene and query on that obstacle set.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np

from ..base.errors import InputError
from . import seams, spatial
from .geometry import ConvexPolyhedron, union_bounds

# Target size of the temporary arrays of one chunk of segment tests.
_CHUNK_BYTES = 48 * 2**20
# Above this many obstacles, box-overlap candidates come from a KD-tree (not all pairs).
_TREE_MIN = 32

_T = TypeVar("_T")


class World:
    """Stacked obstacles with batched segment and point queries.

    Arrays (read-only; K facets, E edges, Vtot vertices over all obstacles):

    - ``facet_normals`` (K, 3), ``facet_offsets`` (K,), ``facet_owner`` (K,) obstacle index;
      obstacle ``j`` owns facets ``facet_start[j]:facet_start[j + 1]``.
    - ``edge_a``, ``edge_b`` (E, 3) end points of all true edges, ``edge_owner`` (E,),
      ``edge_vertex_ids`` (E, 2) GLOBAL vertex ids (vertex i of obstacle j has id
      ``vertex_start[j] + i``), ``vertex_points`` (Vtot, 3), ``vertex_owner`` (Vtot,),
      ``vertex_edges`` list of Vtot int arrays: the edges incident to each vertex.
    - ``aabb_min``, ``aabb_max`` (n, 3) per-obstacle bounding boxes.

    ``tol`` (default 1e-9 x the scene's bounding-box diagonal, at least 1e-12) is the
    depth below which being "inside" does not count. ``block_seams``: see the module
    docstring (default True: a zero-width slit between touching obstacles is no passage).
    """

    def __init__(
        self, obstacles: Sequence[ConvexPolyhedron], tol: float | None = None, block_seams: bool = True
    ) -> None:
        self.obstacles: list[ConvexPolyhedron] = list(obstacles)
        #: what other rooms derive from this world once, by name (see :meth:`derive`)
        self.derived: dict[str, Any] = {}
        self._derive_lock = threading.Lock()
        #: the content key of the original shapes and radius, when :func:`grown_world` built it
        self.shapes_key: str | None = None
        #: the ORIGINAL shapes and the radius they were grown by, when :func:`grown_world`
        #: built it (what the exact clearance of :mod:`.clearance` measures against)
        self.originals: list[ConvexPolyhedron] | None = None
        self.radius = 0.0
        obs = self.obstacles
        self.names: list[str] = [o.name for o in obs]
        b = union_bounds(obs)
        self.bounds = b
        self.diameter = float(np.linalg.norm(b[1] - b[0]))
        if tol is None:
            tol = max(1e-9 * self.diameter, 1e-12)
        if not (np.isfinite(tol) and tol >= 0):
            raise InputError(f"world tolerance must be finite and >= 0, got {tol!r}")
        self.tol = float(tol)
        n = len(obs)
        self.n_obstacles = n
        kf = np.array([len(o.normals) for o in obs], dtype=np.int64)
        ke = np.array([len(o.edges) for o in obs], dtype=np.int64)
        kv = np.array([len(o.vertices) for o in obs], dtype=np.int64)
        self.facet_start = np.r_[0, np.cumsum(kf)].astype(np.int64)
        self.edge_start = np.r_[0, np.cumsum(ke)].astype(np.int64)
        self.vertex_start = np.r_[0, np.cumsum(kv)].astype(np.int64)
        idx = np.arange(n)
        if n:
            self.facet_normals = np.vstack([o.normals for o in obs])
            self.facet_offsets = np.concatenate([o.offsets for o in obs])
            self.vertex_points = np.vstack([o.vertices for o in obs])
            self.edge_vertex_ids = np.vstack([o.edges + self.vertex_start[j] for j, o in enumerate(obs)])
            self.aabb_min = np.stack([o.bounds[0] for o in obs])
            self.aabb_max = np.stack([o.bounds[1] for o in obs])
        else:
            self.facet_normals = np.zeros((0, 3))
            self.facet_offsets = np.zeros(0)
            self.vertex_points = np.zeros((0, 3))
            self.edge_vertex_ids = np.zeros((0, 2), dtype=np.int64)
            self.aabb_min = np.zeros((0, 3))
            self.aabb_max = np.zeros((0, 3))
        self.facet_owner = np.repeat(idx, kf)
        self.edge_owner = np.repeat(idx, ke)
        self.vertex_owner = np.repeat(idx, kv)
        self._max_facets = int(kf.max()) if n else 0
        self.edge_a = self.vertex_points[self.edge_vertex_ids[:, 0]]
        self.edge_b = self.vertex_points[self.edge_vertex_ids[:, 1]]
        self.vertex_free = np.ones(len(self.vertex_points), dtype=bool)
        self._seams_on = False                  # set below; the clipping needs plain tests
        self._clip_edges_by_overlaps()
        self.vertex_edges = self._incidence()
        for a in (self.facet_normals, self.facet_offsets, self.facet_owner, self.edge_a, self.edge_b,
                  self.edge_owner, self.edge_vertex_ids, self.vertex_points, self.vertex_owner, self.aabb_min,
                  self.aabb_max, self.vertex_free):
            a.setflags(write=False)
        self.seams = seams.face_contacts(self)
        self.block_seams = bool(block_seams)
        self._seams_on = self.block_seams and bool(self.seams)
        # spatial index of the segment tests; its boxes are inflated far above round-off
        self._tree = spatial.build_tree(np.ascontiguousarray(self.aabb_min), np.ascontiguousarray(self.aabb_max))
        self._margin = 2.0 * self.tol + 1e-10 * max(self.diameter, float(np.abs(b).max()), 1.0)
        self._kernel_args = (np.ascontiguousarray(self.facet_normals), np.ascontiguousarray(self.facet_offsets),
                             self.facet_start, np.ascontiguousarray(self.aabb_min),
                             np.ascontiguousarray(self.aabb_max), *self._tree, self.tol, self._margin)

    def _incidence(self) -> list[np.ndarray]:
        """Incidence lists vertex -> edges (CSR through a stable sort of both end points)."""
        ne = len(self.edge_vertex_ids)
        ends = self.edge_vertex_ids.reshape(-1)
        eid = np.repeat(np.arange(ne), 2)
        o = np.argsort(ends, kind="stable")
        ptr = np.r_[0, np.cumsum(np.bincount(ends, minlength=len(self.vertex_points)))]
        srt = eid[o]
        return [srt[ptr[i] : ptr[i + 1]] for i in range(len(ptr) - 1)]

    def _clip_edges_by_overlaps(self) -> None:
        """Where obstacles overlap, keep only the parts of each edge outside all others.

        Shortest paths bend only on convex edges of the union of the obstacles: the
        original edges, minus their parts inside another obstacle (the creases where two
        overlapping surfaces meet are concave, and a taut path never bends on them).
        Overlaps are common in configuration space, where growing near obstacles by the
        robot's radius merges them. A clipped edge gets new end points (appended to
        ``vertex_points``); vertices inside another obstacle keep their id but lose
        their edges (``vertex_free`` is False for them).
        """
        E = len(self.edge_a)
        if E == 0 or self.n_obstacles < 2:
            return
        d = self.edge_b - self.edge_a
        cuts = self._edge_cuts(d)
        inside_v = self.points_inside(self.vertex_points) >= 0
        self.vertex_free = ~inside_v
        if not cuts:
            return
        new_pts: list[np.ndarray] = []
        new_owner: list[int] = []
        ev: list[tuple[int, int]] = []
        owners: list[int] = []
        nv = len(self.vertex_points)
        for e in range(E):
            va, vb = (int(x) for x in self.edge_vertex_ids[e])
            if e not in cuts:
                ev.append((va, vb))
                owners.append(int(self.edge_owner[e]))
                continue
            ln = float(np.linalg.norm(d[e]))
            pieces = []
            cur = 0.0
            for a, b in sorted(cuts[e]):
                if a > cur:
                    pieces.append((cur, a))
                cur = max(cur, b)
            if cur < 1.0:
                pieces.append((cur, 1.0))
            for a, b in pieces:
                if (b - a) * ln <= self.tol:
                    continue
                ids = []
                for sv, v0 in ((a, va), (b, vb)):
                    if sv in (0.0, 1.0):
                        ids.append(v0)
                    else:
                        new_pts.append(self.edge_a[e] + sv * d[e])
                        new_owner.append(int(self.edge_owner[e]))
                        ids.append(nv + len(new_pts) - 1)
                ev.append((ids[0], ids[1]))
                owners.append(int(self.edge_owner[e]))
        if new_pts:
            self.vertex_points = np.vstack([self.vertex_points, np.asarray(new_pts)])
            self.vertex_owner = np.concatenate([self.vertex_owner, np.asarray(new_owner, dtype=np.int64)])
            self.vertex_free = np.concatenate([self.vertex_free, np.ones(len(new_pts), dtype=bool)])
        self.edge_vertex_ids = np.asarray(ev, dtype=np.int64).reshape(-1, 2)
        self.edge_owner = np.asarray(owners, dtype=np.int64)
        self.edge_a = self.vertex_points[self.edge_vertex_ids[:, 0]]
        self.edge_b = self.vertex_points[self.edge_vertex_ids[:, 1]]

    def _edge_cuts(self, d: np.ndarray) -> dict[int, list[tuple[float, float]]]:
        """Per edge (directions ``d``), the parameter intervals of its parts inside another
        obstacle: the (edge, obstacle) pairs whose boxes overlap (a KD-tree above
        ``_TREE_MIN`` obstacles), each cut by the compiled :func:`.spatial.pair_intervals`.
        (A grown scan of 45 pieces of up to 1 633 facets and 16 k edges: 14.4 s with one
        numpy (edges x facets) block per obstacle, most of the world's build.)"""
        E = len(self.edge_a)
        emin = np.minimum(self.edge_a, self.edge_b)
        emax = np.maximum(self.edge_a, self.edge_b)
        t = self.tol
        if self.n_obstacles > _TREE_MIN:
            ie, jo = spatial.overlapping_boxes(emin, emax, self.aabb_min, self.aabb_max)
        else:
            jo, ie = (x.ravel() for x in np.meshgrid(np.arange(self.n_obstacles), np.arange(E), indexing="ij"))
        hit = np.all(emin[ie] < self.aabb_max[jo] - t, axis=1) & np.all(emax[ie] > self.aabb_min[jo] + t, axis=1)
        hit &= self.edge_owner[ie] != jo
        ie, jo = ie[hit], jo[hit]
        lo = np.empty(len(ie))
        hi = np.empty(len(ie))
        spatial.pair_intervals(np.ascontiguousarray(self.edge_a), np.ascontiguousarray(d), ie, jo,
                               np.ascontiguousarray(self.facet_normals), np.ascontiguousarray(self.facet_offsets),
                               self.facet_start, self.tol, lo, hi)
        ln = np.linalg.norm(d[ie], axis=1)
        inside = (hi > lo) & ((hi - lo) * ln > self.tol)
        cuts: dict[int, list[tuple[float, float]]] = {}
        for e, a, b in zip(ie[inside].tolist(), lo[inside].tolist(), hi[inside].tolist()):
            cuts.setdefault(e, []).append((a, b))
        return cuts

    def derive(self, name: str, make: Callable[[World], _T]) -> _T:
        """``make(self)``, computed once per world and kept under ``name`` (thread-safe:
        concurrent callers wait for one computation). How a higher room keeps what it
        derives from a world (the legs' prepared scene) without the world knowing it."""
        with self._derive_lock:
            if name not in self.derived:
                self.derived[name] = make(self)
            return self.derived[name]

    def forget_derived(self) -> None:
        """Drop what was derived from this world. Derived data refers back to its world (the
        prepared scene keeps ``world``), a reference cycle that only the cyclic garbage
        collector frees; in a process with a large heap (the node: rclpy, numba) its full
        collections are rare, so the worlds of many plans, with their seeding graphs, were
        kept for hundreds of plans (the node grew 7-15 MiB per 100 plans). A world leaving
        :func:`grown_world`'s table forgets its derived data, so that it is freed by
        reference counting as soon as the last plan using it ends."""
        with self._derive_lock:
            self.derived.clear()

    def __repr__(self) -> str:
        return (
            f"World({self.n_obstacles} obstacles, {len(self.facet_normals)} facets, "
            f"{len(self.edge_a)} edges, tol={self.tol:.3g})"
        )

    # ------------------------------------------------------------------ segments
    def _chunk(self, width: int) -> int:
        return max(256, _CHUNK_BYTES // (8 * 6 * max(1, width)))

    def _interval(self, j: int, P: np.ndarray, D: np.ndarray, shrink: float) -> tuple[np.ndarray, np.ndarray]:
        """Parameter interval ``[s_lo, s_hi]`` of ``{s in [0, 1] : n_k . (P + s D) < b_k - shrink}``
        for all facets k of obstacle j (empty when s_hi <= s_lo); in row chunks, so that its
        (rows x facets) temporaries stay within ``_CHUNK_BYTES`` (a grown scan piece of 1 633
        facets against 100 k edges: 1.2 GiB each at once)."""
        f0, f1 = self.facet_start[j], self.facet_start[j + 1]
        N = self.facet_normals[f0:f1]
        b = self.facet_offsets[f0:f1] - shrink
        lo_out = np.empty(len(P))
        hi_out = np.empty(len(P))
        step = self._chunk(len(N))
        for a in range(0, len(P), step):
            num = b - P[a:a + step] @ N.T  # (m, k): need s * den < num
            den = D[a:a + step] @ N.T
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = num / den
            # den > 0: upper bound s < ratio; den < 0: lower bound s > ratio;
            # den == 0: all s if num > 0, none otherwise.
            lo = np.where(den < 0, ratio, -np.inf)
            lo[(den == 0) & (num <= 0)] = np.inf
            hi = np.where(den > 0, ratio, np.inf)
            lo_out[a:a + step] = np.maximum(lo.max(axis=1), 0.0)
            hi_out[a:a + step] = np.minimum(hi.min(axis=1), 1.0)
        return lo_out, hi_out

    @staticmethod
    def _as_segments(P: Any, Q: Any) -> tuple[np.ndarray, np.ndarray]:
        P = np.ascontiguousarray(np.asarray(P, dtype=np.float64).reshape(-1, 3))
        Q = np.ascontiguousarray(np.asarray(Q, dtype=np.float64).reshape(-1, 3))
        if P.shape != Q.shape:
            raise InputError(f"segment end point arrays differ in shape: {P.shape} vs {Q.shape}")
        return P, Q

    def segment_blockers(self, P: Any, Q: Any) -> np.ndarray:
        """(M,) int: an obstacle whose interior the segment ``P[i] -> Q[i]`` passes through
        (the first the compiled test meets, not necessarily the lowest-numbered), -1 if
        none. Seams are not looked at (see :meth:`seam_step`)."""
        P, Q = self._as_segments(P, Q)
        if len(P) == 0 or self.n_obstacles == 0:
            return np.full(len(P), -1, dtype=np.int64)
        return spatial.segments_first_block(P, Q, *self._kernel_args)

    def seam_step(self, P: np.ndarray, Q: np.ndarray, todo: np.ndarray) -> np.ndarray:
        """(M,) bool: the segments among ``todo`` (bool mask) that lie in a seam, when seams
        block (``block_seams``); all False otherwise. The one point where seams enter the
        segment test."""
        out = np.zeros(len(P), dtype=bool)
        if self._seams_on and todo.any():
            for ii, _, _ in seams.segments_in_seams(self, P, Q, np.flatnonzero(todo)):
                out[ii] = True
        return out

    def segments_blocked(self, P: Any, Q: Any) -> np.ndarray:
        """(M,) bool: True where the segment ``P[i] -> Q[i]`` passes through the interior of
        some obstacle (by more than ``tol``). Touching a face, running along a face or an
        edge, or ending on the surface is not blocked. Each answer depends on the segment
        alone (not on the batch, nor on its direction)."""
        P, Q = self._as_segments(P, Q)
        blocked = self.segment_blockers(P, Q) >= 0
        return blocked | self.seam_step(P, Q, ~blocked)

    def segments_blocked_by(self, P: Any, Q: Any) -> np.ndarray:
        """(M, n_obstacles) bool: which obstacles' interiors each segment passes through."""
        P, Q = self._as_segments(P, Q)
        out = np.zeros((len(P), self.n_obstacles), dtype=bool)
        if len(P) == 0 or self.n_obstacles == 0:
            return out
        spatial.segments_all_blocks(P, Q, *self._kernel_args, out)
        if self._seams_on:
            for ii, j, k in seams.segments_in_seams(self, P, Q, np.arange(len(P))):
                out[ii, j] = True
                out[ii, k] = True
        return out

    def first_blocking(self, P: Any, Q: Any) -> np.ndarray:
        """(M,) int: index of the lowest-numbered obstacle each segment passes through, -1 if none."""
        b = self.segments_blocked_by(P, Q)
        return np.where(b.any(axis=1), np.argmax(b, axis=1), -1) if b.shape[1] else np.full(len(b), -1)

    def polyline_blocked(self, points: Any) -> bool:
        """True if any segment of the polyline ``points`` (k, 3) is blocked."""
        x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(x) < 2:
            return False
        return bool(self.segments_blocked(x[:-1], x[1:]).any())

    # ------------------------------------------------------------------ points
    def points_inside(self, X: Any) -> np.ndarray:
        """(M,) int: index of the (lowest-numbered) obstacle that contains each point
        strictly, deeper than ``tol``; -1 if none (on the surface counts as outside)."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(X), -1, dtype=np.int64)
        if len(X) == 0 or self.n_obstacles == 0:
            return out
        step = self._chunk(self._max_facets + self.n_obstacles)
        t = self.tol
        if self.n_obstacles > _TREE_MIN:
            step = len(X)
        for c0 in range(0, len(X), step):
            x = X[c0 : c0 + step]
            res = np.full(len(x), -1, dtype=np.int64)
            if self.n_obstacles > _TREE_MIN:
                ip, jo = spatial.overlapping_boxes(x, x, self.aabb_min, self.aabb_max)
                sp = np.searchsorted(jo, np.arange(self.n_obstacles + 1))
                groups = ((j, ip[sp[j]:sp[j + 1]]) for j in np.unique(jo))
            else:
                cand = np.all(x[:, None, :] < self.aabb_max[None] - t, axis=2) & np.all(
                    x[:, None, :] > self.aabb_min[None] + t, axis=2
                )
                groups = ((j, np.flatnonzero(cand[:, j])) for j in np.flatnonzero(cand.any(axis=0)))
            for j, cj in groups:
                cj = cj[np.all(x[cj] < self.aabb_max[j] - t, axis=1) & np.all(x[cj] > self.aabb_min[j] + t, axis=1)]
                idx = cj[res[cj] < 0]
                if len(idx):
                    f0, f1 = self.facet_start[j], self.facet_start[j + 1]
                    ins = np.all(x[idx] @ self.facet_normals[f0:f1].T < self.facet_offsets[f0:f1] - t, axis=1)
                    res[idx[ins]] = j
            if self._seams_on:
                res = seams.points_in_seams(self, x, res)
            out[c0 : c0 + step] = res
        return out

    def depth(self, X: Any) -> np.ndarray:
        """(M, n_obstacles): ``min_k (b_k - n_k . x)`` per obstacle — the depth inside
        (positive) or minus a lower bound of the distance outside (negative)."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, 3)
        g = X @ self.facet_normals.T - self.facet_offsets
        if self.n_obstacles == 0:
            return np.zeros((len(X), 0))
        return -np.maximum.reduceat(g, self.facet_start[:-1], axis=1)


_GROWN: OrderedDict[str, World] = OrderedDict()
_GROWN_LOCK = threading.Lock()
#: How many grown worlds are kept by content (each holds its derived data, e.g. a seeding graph).
GROWN_KEEP = 8


def shapes_key(obstacles: Sequence[ConvexPolyhedron], robot_radius: float) -> str:
    """A content hash of original shapes (names and vertices, in order) and a radius."""
    h = hashlib.sha256(np.float64(robot_radius).tobytes())
    for o in obstacles:
        h.update(o.name.encode())
        h.update(np.ascontiguousarray(o.vertices, dtype=np.float64).tobytes())
    return h.hexdigest()


def grown_world(obstacles: Sequence[ConvexPolyhedron], robot_radius: float = 0.0) -> World:
    """The World of ``obstacles`` (ORIGINAL shapes) grown by ``robot_radius``: the same
    object as for any earlier call with equal shapes and radius among the last
    :data:`GROWN_KEEP`, so that repeated queries on one obstacle set (the node's
    ``plan_path``, a replanning loop) share what is derived from it."""
    r = float(robot_radius)
    key = shapes_key(obstacles, r)
    with _GROWN_LOCK:
        w = _GROWN.get(key)
        if w is not None:
            _GROWN.move_to_end(key)
            return w
    w = World([o.grown(r) for o in obstacles])
    w.shapes_key = key
    w.originals, w.radius = list(obstacles), r
    with _GROWN_LOCK:
        w = _GROWN.setdefault(key, w)
        while len(_GROWN) > GROWN_KEEP:
            _GROWN.popitem(last=False)[1].forget_derived()
    return w


def forget_grown_worlds(keep: Sequence[World] = ()) -> None:
    """Forget the worlds kept by content but those in ``keep``: a benchmark's 'from
    scratch' run must not find the seeding graph an earlier plan built on the same
    obstacles; a replan may find the one its previous plan built."""
    with _GROWN_LOCK:
        kept = {id(w) for w in keep}
        for w in _GROWN.values():
            if id(w) not in kept:
                w.forget_derived()
        _GROWN.clear()
        for w in keep:
            if w.shapes_key is not None:
                _GROWN[w.shapes_key] = w
