"""A visibility graph over obstacle edge points, used to seed the MGA.

In 3D the classic VGraph over vertices is not exact (shortest paths bend on edge
interiors), which is why the paper uses MGA + RCA. The graph is still an excellent
*seed*: its nodes are every obstacle vertex and ``k`` interior sample points on every
obstacle edge (the paper's "Modified VGraph"); two nodes are joined when the segment
between them does not enter any obstacle's interior. Each graph path is feasible
(collision-free), so its length is an upper bound on the pair's shortest path, and the
edges it bends on are the MGA's seed chromosome.

The graph comes in two parts, since only one of them depends on the goals:

- :class:`ObstacleGraph`: the obstacle nodes and the links between them, built ONCE per
  obstacle set (its cost grows with the square of the node count) and kept by the
  prepared scene (:class:`~.legs.PreparedScene`);
- :class:`VisibilityGraph`: that graph with a set of points (goals, or the two ends of
  one leg) connected to the obstacle nodes they see (:meth:`ObstacleGraph.connect`, a
  linear number of tests), searched by Dijkstra from the points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .world import World


@dataclass
class GraphPath:
    """One graph path between two points: its nodes (the two points first and last)."""

    nodes: np.ndarray          # (k,) graph node indices, point i first and point j last
    points: np.ndarray         # (k, 3)
    length: float


def _timed_chunks(n: int, largest: int, deadline: float | None, step_s: float = 0.05):
    """Chunks ``(start, stop)`` of ``range(n)``, sized so that each takes about ``step_s``
    seconds (measured on the previous ones, at most ``largest``), so that a ``deadline``
    is noticed within about that time; yields ``(start, -1)`` once it has passed."""
    size = min(largest, 2048)
    s = 0
    while s < n:
        t = time.monotonic()
        if deadline is not None and t > deadline:
            yield s, -1
            return
        e = min(n, s + size)
        yield s, e
        dt = time.monotonic() - t
        size = int(min(largest, max(256, size * min(4.0, step_s / max(dt, 1e-6)))))
        s = e


def _tangent_keep(nrm: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Links leaving obstacle nodes with incident facet normals ``nrm`` (M, F, 3), NaN
    padded, in unit directions ``w`` (M, 3) that can lie on a locally shortest path.

    A link leaving in a direction w with n_f . w > 0 for every incident facet f (into the
    open region in front of all its facets) forces the other link at the node into the
    obstacle for the path to be taut ((w_in + w_out) . n_f <= 0 at a bend), and a link
    with n_f . w < 0 for every f enters the obstacle at once: both are dropped before the
    exact test (a necessary condition only). Nodes without normals keep every link.
    """
    eps = 1e-9
    dots = np.einsum("mfk,mk->mf", nrm, w)
    has = ~np.isnan(dots[:, 0])
    lo = np.min(np.where(np.isnan(dots), np.inf, dots), axis=1)
    hi = np.max(np.where(np.isnan(dots), -np.inf, dots), axis=1)
    return ~(has & ((lo > eps) | (hi < -eps)))


class ObstacleGraph:
    """The obstacle part of the seeding graph: nodes on obstacle edges and their links.

    Nodes: every obstacle vertex outside the other obstacles (``node_vertex`` gives its
    global vertex id, -1 otherwise), then ``k`` interior samples per obstacle edge
    (``node_edge`` their edge, -1 otherwise; ``node_t`` the edge parameter), fewer on
    edges shorter than ``(k + 1) min_spacing``. ``edges``: only these obstacle edges (and
    their end points) become nodes; every obstacle still blocks.

    ``deadline`` (a ``time.monotonic()`` value) stops the link tests early: ``complete``
    is then False and the graph lacks links (callers must not keep such a graph).
    """

    def __init__(self, world: World, samples_per_edge: int = 3, min_spacing: float = 0.0,
                 deadline: float | None = None, chunk: int = 200_000, edges: np.ndarray | None = None) -> None:
        t0 = time.monotonic()
        self.world = world
        k = int(samples_per_edge)
        self.samples_per_edge = k
        self.min_spacing = float(min_spacing)
        vids = np.flatnonzero(np.asarray(world.vertex_free))   # vertices inside another obstacle: no edges
        eids = np.arange(len(np.asarray(world.edge_a))) if edges is None else np.asarray(edges, np.int64)
        if edges is not None:
            vids = np.intersect1d(vids, np.asarray(world.edge_vertex_ids)[eids].ravel())
        verts = np.asarray(world.vertex_points, dtype=float).reshape(-1, 3)[vids]
        ea = np.asarray(world.edge_a, dtype=float).reshape(-1, 3)[eids]
        eb = np.asarray(world.edge_b, dtype=float).reshape(-1, 3)[eids]
        # k interior samples per edge, fewer on edges too short to space them at least
        # ``min_spacing`` apart: k_e = min(k, floor(l_e / min_spacing)). (Counts relative to
        # each obstacle's longest edge were tried: they lost homotopy classes on shelves.)
        ln = np.linalg.norm(eb - ea, axis=1)
        if min_spacing > 0:
            ke = np.minimum(np.floor(ln / min_spacing), max(k, 0)).astype(np.int64)
        else:
            ke = np.full(len(ea), max(k, 0), dtype=np.int64)
        e_loc = np.repeat(np.arange(len(ea)), ke)
        e_of = eids[e_loc]
        t_of = np.concatenate([np.arange(1, c + 1) / (c + 1) for c in ke]) if len(e_of) else np.zeros(0)
        samples = ea[e_loc] + t_of[:, None] * (eb - ea)[e_loc]
        self.nodes = np.vstack([verts, samples]).reshape(-1, 3)
        n = self.n = len(self.nodes)
        self.n_vertex_nodes = len(verts)
        self.node_edge = np.full(n, -1, dtype=np.int64)
        self.node_edge[len(verts):] = e_of
        self.node_t = np.zeros(n)
        self.node_t[len(verts):] = t_of
        self.node_vertex = np.full(n, -1, dtype=np.int64)
        self.node_vertex[:len(verts)] = vids
        owners = np.concatenate([np.asarray(world.vertex_owner)[vids], np.asarray(world.edge_owner)[e_of]])
        self.normals = self._incident_normals(world, owners.astype(np.int64))     # (N, F, 3)

        # all pairs i < j in row-major order, generated per chunk (never all at once)
        cum = np.r_[0, np.cumsum(np.arange(n - 1, -1, -1, dtype=np.int64))]      # pairs before row i
        la: list[np.ndarray] = []
        lb: list[np.ndarray] = []
        self.complete = True
        for s, e in _timed_chunks(int(cum[-1]), chunk, deadline):
            if e < 0:
                self.complete = False
                break
            idx = np.arange(s, e, dtype=np.int64)
            a = np.searchsorted(cum, idx, side="right") - 1
            b = a + 1 + (idx - cum[a])
            d = self.nodes[b] - self.nodes[a]
            d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
            useful = _tangent_keep(self.normals[a], d) & _tangent_keep(self.normals[b], -d)
            a, b = a[useful], b[useful]
            free = ~world.segments_blocked(self.nodes[a], self.nodes[b])
            la.append(a[free])
            lb.append(b[free])
        a = np.concatenate(la) if la else np.zeros(0, np.int64)
        b = np.concatenate(lb) if lb else np.zeros(0, np.int64)
        w = np.maximum(np.linalg.norm(self.nodes[a] - self.nodes[b], axis=1), 1e-300)
        adj = csr_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
        adj.sort_indices()
        self.adjacency = adj
        self.n_links = len(a)
        self.build_time = time.monotonic() - t0

    def _incident_normals(self, world: World, owners: np.ndarray) -> np.ndarray:
        """Outward normals of the facets that contain each node (NaN padded), per node:
        a vertex node gets every facet of its obstacle through it, an edge sample the
        two facets of its edge."""
        n = len(self.nodes)
        fn = np.asarray(world.facet_normals, dtype=float)
        fo = np.asarray(world.facet_offsets, dtype=float)
        fs = np.asarray(world.facet_start)
        width = int(np.max(np.diff(fs))) if len(fs) > 1 else 0
        out = np.full((n, max(width, 1), 3), np.nan)
        tol = 1e3 * world.tol
        order = np.argsort(owners, kind="stable")
        bounds = np.searchsorted(owners[order], np.arange(len(fs)))
        for j in np.unique(owners):
            nodes = order[bounds[j]:bounds[j + 1]]
            f0, f1 = int(fs[j]), int(fs[j + 1])
            on = np.abs(self.nodes[nodes] @ fn[f0:f1].T - fo[f0:f1]) <= tol      # (len, F_j)
            r, c = np.nonzero(on)
            out[nodes[r], c] = fn[f0 + c]
        return out

    def connect(self, points: np.ndarray, deadline: float | None = None,
                chunk: int = 200_000) -> VisibilityGraph:
        """The graph with ``points`` (m, 3) linked to every obstacle node each one sees.

        Per point, only links that pass the tangent test at their obstacle end are
        tested exactly (batched, ``m x N`` candidates at most: linear in the graph)."""
        return VisibilityGraph.connected(self, points, deadline=deadline, chunk=chunk)


class VisibilityGraph:
    """An :class:`ObstacleGraph` with points connected, searched from the points.

    Node layout: ``[0, N)`` the obstacle nodes, ``[N, N + m)`` the points. A point has
    out-links only (to the obstacle nodes it sees), so that no graph path passes
    *through* another point; reaching point ``j`` is the last step, taken over ``j``'s
    links (:meth:`distance`). The obstacle graph is symmetric, so the tree from ``j``
    read backwards gives every ``v -> j`` half path (:meth:`via_paths`).

    ``VisibilityGraph(world, points, ...)`` builds its own obstacle graph (a one-off
    graph); :meth:`ObstacleGraph.connect` reuses a prepared one.
    """

    def __init__(self, world: World, points: np.ndarray, samples_per_edge: int = 3,
                 deadline: float | None = None, chunk: int = 200_000, min_spacing: float = 0.0,
                 edges: np.ndarray | None = None) -> None:
        og = ObstacleGraph(world, samples_per_edge, min_spacing=min_spacing, deadline=deadline, chunk=chunk,
                           edges=edges)
        self._setup(og, points, deadline, chunk)

    @classmethod
    def connected(cls, og: ObstacleGraph, points: np.ndarray, deadline: float | None = None,
                  chunk: int = 200_000) -> VisibilityGraph:
        """``og`` with ``points`` connected (see :meth:`ObstacleGraph.connect`)."""
        self = cls.__new__(cls)
        self._setup(og, points, deadline, chunk)
        return self

    def _setup(self, og: ObstacleGraph, points: np.ndarray, deadline: float | None, chunk: int) -> None:
        t0 = time.monotonic()
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        self.obstacle_graph = og
        self.world = og.world
        self.samples_per_edge = og.samples_per_edge
        self.m = m = len(pts)
        N = og.n
        self.n_obstacle_nodes = N
        self.nodes = np.vstack([og.nodes, pts])
        self.node_edge = np.r_[og.node_edge, np.full(m, -1, np.int64)]
        self.node_vertex = np.r_[og.node_vertex, np.full(m, -1, np.int64)]
        self.node_t = np.r_[og.node_t, np.zeros(m)]
        self.complete = og.complete
        # point -> obstacle-node candidates, tangent-filtered at the obstacle end, tested in chunks
        pi = np.repeat(np.arange(m), N)
        vi = np.tile(np.arange(N), m)
        keep: list[np.ndarray] = []
        for s, e in _timed_chunks(len(pi), chunk, deadline):
            if e < 0:
                self.complete = False
                break
            a, b = pi[s:e], vi[s:e]
            d = pts[a] - og.nodes[b]
            d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
            useful = np.flatnonzero(_tangent_keep(og.normals[b], d))
            free = ~og.world.segments_blocked(pts[a[useful]], og.nodes[b[useful]])
            keep.append(useful[free] + s)
        idx = np.concatenate(keep) if keep else np.zeros(0, np.int64)
        la, lv = pi[idx], vi[idx]                       # sorted by point, then node
        lw = np.maximum(np.linalg.norm(pts[la] - og.nodes[lv], axis=1), 1e-300)
        self.link_point, self.link_node, self.link_length = la, lv, lw
        self.link_ptr = np.searchsorted(la, np.arange(m + 1))
        adj = og.adjacency
        indptr = np.r_[adj.indptr, adj.indptr[-1] + self.link_ptr[1:]]
        self.graph = csr_matrix((np.r_[adj.data, lw], np.r_[adj.indices, lv], indptr), shape=(N + m, N + m))
        self.n_links = og.n_links + len(idx)
        self.build_time = og.build_time + (time.monotonic() - t0)
        self._dist: dict[int, np.ndarray] = {}
        self._pred: dict[int, np.ndarray] = {}

    def solve(self, sources: np.ndarray | list[int] | None = None) -> None:
        """Dijkstra from the points ``sources`` (default: all), one call for the new ones."""
        src = range(self.m) if sources is None else sources
        todo = sorted({int(s) for s in src} - set(self._dist))
        if not todo:
            return
        N = self.n_obstacle_nodes
        dist, pred = dijkstra(self.graph, directed=True, indices=np.asarray(todo) + N, return_predecessors=True)
        for r, s in enumerate(todo):
            self._dist[s] = dist[r]
            self._pred[s] = pred[r]

    def _last_step(self, i: int, j: int) -> tuple[float, int]:
        """Distance from point i to point j and the obstacle node of the last step (-1: none)."""
        self.solve([i])
        a, b = self.link_ptr[j], self.link_ptr[j + 1]
        if a == b:
            return np.inf, -1
        tot = self._dist[i][self.link_node[a:b]] + self.link_length[a:b]
        k = int(np.argmin(tot))
        return float(tot[k]), int(self.link_node[a + k])

    def distance(self, i: int, j: int) -> float:
        """Graph distance from point ``i`` to point ``j`` (inf when disconnected)."""
        return self._last_step(i, j)[0]

    def _walk(self, src: int, node: int) -> list[int]:
        """Nodes of the tree path from point ``src`` to ``node`` (inclusive, src first)."""
        pred = self._pred[src]
        root = self.n_obstacle_nodes + src
        seq = [node]
        cur = node
        while cur != root:
            cur = int(pred[cur])
            if cur < 0:
                return []
            seq.append(cur)
        seq.reverse()
        return seq

    def path(self, i: int, j: int) -> GraphPath | None:
        """The shortest graph path from point ``i`` to point ``j``, or None when disconnected."""
        d, v = self._last_step(i, j)
        if v < 0 or not np.isfinite(d):
            return None
        a = self._walk(i, v)
        if not a:
            return None
        nodes = np.asarray(a + [self.n_obstacle_nodes + j], dtype=np.int64)
        return GraphPath(nodes=nodes, points=self.nodes[nodes], length=d)

    def via_paths(self, i: int, j: int, slack: float = 0.1, max_paths: int = 48) -> list[GraphPath]:
        """Diverse graph paths from point ``i`` to point ``j``: the best path through each node.

        For every obstacle node v, d_i(v) + d_j(v) is the length of the shortest path
        forced through v (the tree from j read backwards gives the v -> j half). Nodes
        within ``(1 + slack)`` of the best give up to ``max_paths`` distinct paths,
        shortest first: seeds from other homotopy classes that a coarse graph may rank
        wrongly.
        """
        self.solve([i, j])
        N = self.n_obstacle_nodes
        total = self._dist[i][:N] + self._dist[j][:N]
        best = float(np.min(total)) if len(total) else np.inf
        if not np.isfinite(best):
            return []
        cand = np.flatnonzero(total <= best * (1 + slack))
        cand = cand[np.argsort(total[cand], kind="stable")]
        out: list[GraphPath] = []
        seen: set[tuple[int, ...]] = set()
        for v in cand:
            a = self._walk(i, int(v))
            b = self._walk(j, int(v))
            if not a or not b:
                continue
            seq = a + b[::-1][1:]
            key = tuple(seq[1:-1])
            if key in seen:
                continue
            seen.add(key)
            nodes = np.asarray(seq, dtype=np.int64)
            out.append(GraphPath(nodes=nodes, points=self.nodes[nodes], length=float(total[v])))
            if len(out) >= max_paths:
                break
        return out
