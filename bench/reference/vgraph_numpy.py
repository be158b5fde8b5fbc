"""The former numpy VisibilityGraph (its link test the former numpy segment test), kept to
measure the compiled link test against.

A visibility graph over obstacle edge points, used to seed the MGA.

In 3D the classic VGraph over vertices is not exact (shortest paths bend on edge
interiors), which is why the paper uses MGA + RCA. The graph is still an excellent
*seed*: its nodes are the goals, every obstacle vertex and ``k`` interior sample points
on every obstacle edge (the paper's "Modified VGraph"); two nodes are joined when the
segment between them does not enter any obstacle's interior. One graph serves every
goal pair: a multi-source Dijkstra from every goal gives all pairwise graph paths at once.
Each graph path is feasible (collision-free), so its length is an upper bound on the
pair's shortest path, and the edges it bends on are the MGA's seed chromosome.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from bench.reference import world_numpy
from pathcoord_ros.core.base.termination import NEVER, Termination
from pathcoord_ros.core.world.world import World


@dataclass
class GraphPath:
    """One graph path between two goals: its nodes and, per intermediate node, its edge(s)."""

    nodes: np.ndarray          # (k,) graph node indices, goal first and last
    points: np.ndarray         # (k, 3)
    length: float


class VisibilityGraph:
    """The visibility graph of ``points`` (goals) and sample points on every obstacle edge.

    Node layout: ``[0, m)`` the goals (source copies), ``[m, 2m)`` the goals again (sink
    copies), then every obstacle vertex outside the other obstacles (``node_vertex``
    gives its global vertex id), then ``k`` interior samples per obstacle edge. ``node_edge[i]`` is
    the obstacle edge an interior sample lies on (-1 otherwise), ``node_vertex[i]`` the
    global vertex id of a vertex node (-1 otherwise).
    """

    def __init__(self, world: World, points: np.ndarray, samples_per_edge: int = 3,
                 stop: Termination = NEVER, chunk: int = 200_000, min_spacing: float = 0.0,
                 edges: np.ndarray | None = None) -> None:
        t0 = time.monotonic()
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        self.world = world
        self.m = m = len(pts)
        k = int(samples_per_edge)
        self.samples_per_edge = k
        # vertices inside another obstacle (overlaps) have no edges left: not nodes
        vids = np.flatnonzero(np.asarray(world.vertex_free))
        # ``edges``: only these obstacle edges (and their end points) become nodes; every
        # obstacle still blocks (a single query needs only the edges its ellipsoid meets)
        eids = np.arange(len(np.asarray(world.edge_a))) if edges is None else np.asarray(edges, np.int64)
        if edges is not None:
            vids = np.intersect1d(vids, np.asarray(world.edge_vertex_ids)[eids].ravel())
        verts = np.asarray(world.vertex_points, dtype=float).reshape(-1, 3)[vids]
        ea = np.asarray(world.edge_a, dtype=float).reshape(-1, 3)[eids]
        eb = np.asarray(world.edge_b, dtype=float).reshape(-1, 3)[eids]
        n_edges = len(ea)
        # k interior samples per edge, fewer on edges too short to space them at least
        # ``min_spacing`` apart: k_e = min(k, floor(l_e / min_spacing)). (Counts relative to
        # each obstacle's longest edge were tried: they lost homotopy classes on shelves.)
        ln = np.linalg.norm(eb - ea, axis=1)
        if min_spacing > 0:
            ke = np.minimum(np.floor(ln / min_spacing), max(k, 0)).astype(np.int64)
        else:
            ke = np.full(n_edges, max(k, 0), dtype=np.int64)
        e_loc = np.repeat(np.arange(n_edges), ke)
        e_of = eids[e_loc]                         # global edge id of every interior sample
        t_of = (np.concatenate([np.arange(1, c + 1) / (c + 1) for c in ke]) if len(e_of) else np.zeros(0))
        samples = ea[e_loc] + t_of[:, None] * (eb - ea)[e_loc]
        obst = np.vstack([verts, samples])
        n_obst = len(obst)
        # Goals appear twice, as a source copy (out-links only) and a sink copy (in-links
        # only), so that no graph path passes *through* another goal.
        self.nodes = np.vstack([pts, pts, obst])
        n = len(self.nodes)
        off = 2 * m
        self.node_edge = np.full(n, -1, dtype=np.int64)
        self.node_edge[off + len(verts):] = e_of
        self.node_t = np.zeros(n)                # edge parameter of an interior sample
        self.node_t[off + len(verts):] = t_of
        self.node_vertex = np.full(n, -1, dtype=np.int64)
        self.node_vertex[off:off + len(verts)] = vids

        # Obstacle-node pairs (i < j) and goal-obstacle pairs, tested in chunks.
        oi, oj = np.triu_indices(n_obst, k=1)
        gi, gj = np.meshgrid(np.arange(m), np.arange(n_obst), indexing="ij")
        cand_a = np.concatenate([oi + off, gi.ravel()])
        cand_b = np.concatenate([oj + off, gj.ravel() + off])
        keep: list[np.ndarray] = []
        self.complete = True
        nrm = self._incident_normals(world, vids, e_of)             # (N, F, 3), NaN padded
        for s in range(0, len(cand_a), chunk):
            if stop.should_stop():
                self.complete = False
                break
            a, b = cand_a[s:s + chunk], cand_b[s:s + chunk]
            useful = self._tangent(nrm, a, b)
            a, b = a[useful], b[useful]
            free = ~world_numpy.segments_blocked(world, self.nodes[a], self.nodes[b])
            keep.append(np.flatnonzero(useful)[free] + s)
        idx = np.concatenate(keep) if keep else np.zeros(0, np.int64)
        a, b = cand_a[idx], cand_b[idx]
        w = np.maximum(np.linalg.norm(self.nodes[a] - self.nodes[b], axis=1), 1e-300)
        is_goal = a < m                      # goal (source copy) -> obstacle node
        rows = np.concatenate([a, b[~is_goal], b[is_goal]])
        cols = np.concatenate([b, a[~is_goal], a[is_goal] + m])   # obstacle -> sink copy
        ww = np.concatenate([w, w[~is_goal], w[is_goal]])
        self.graph = coo_matrix((ww, (rows, cols)), shape=(n, n)).tocsr()
        self.n_links = len(idx)
        self.build_time = time.monotonic() - t0
        self._dist: np.ndarray | None = None
        self._pred: np.ndarray | None = None

    def _incident_normals(self, world: World, vids: np.ndarray, e_of: np.ndarray) -> np.ndarray:
        """Outward normals of the facets that contain each node (NaN padded), per node.

        A vertex node gets every facet of its obstacle through it, an edge sample the two
        facets of its edge; goal nodes get none.
        """
        n = len(self.nodes)
        fn = np.asarray(world.facet_normals, dtype=float)
        fo = np.asarray(world.facet_offsets, dtype=float)
        fs = np.asarray(world.facet_start)
        owner_v = np.asarray(world.vertex_owner)
        owner_e = np.asarray(world.edge_owner)
        off = 2 * self.m
        owners = np.full(n, -1, dtype=np.int64)
        owners[off:off + len(vids)] = owner_v[vids]
        owners[off + len(vids):] = owner_e[e_of]
        width = int(np.max(np.diff(fs))) if len(fs) > 1 else 0
        out = np.full((n, max(width, 1), 3), np.nan)
        tol = 1e3 * world.tol
        for j in range(len(fs) - 1):
            nodes = np.flatnonzero(owners == j)
            if not len(nodes):
                continue
            f0, f1 = int(fs[j]), int(fs[j + 1])
            on = np.abs(self.nodes[nodes] @ fn[f0:f1].T - fo[f0:f1]) <= tol      # (len, F_j)
            for c in range(f1 - f0):
                sel = nodes[on[:, c]]
                out[sel, c] = fn[f0 + c]
        return out

    def _tangent(self, nrm: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Links that can lie on a locally shortest path (a necessary condition).

        At an obstacle node u with incident facet normals n_f, a link leaving in a
        direction w with n_f . w > 0 for every f (into the open region in front of all
        its facets) forces the other link at u into the obstacle for the path to be taut
        ((w_in + w_out) . n_f <= 0 at a bend): dropped at the nodes on their obstacle's
        first facet (the padded layout's first column). A link with n_f . w < -enter
        for every f enters the obstacle at once (``enter``: the link's far end 10 x tol
        below the facets, at least 1e-9): dropped at every obstacle node.
        """
        d = self.nodes[b] - self.nodes[a]
        ln = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        d /= ln
        eps = 1e-9
        enter = np.maximum(eps, 10.0 * self.world.tol / ln[:, 0])
        keep = np.ones(len(a), dtype=bool)
        for ends, w in ((a, d), (b, -d)):
            dots = np.einsum("mfk,mk->mf", nrm[ends], w)
            first = ~np.isnan(dots[:, 0])
            some = ~np.all(np.isnan(dots), axis=1)
            lo = np.nanmin(np.where(np.isnan(dots), np.inf, dots), axis=1)
            hi = np.nanmax(np.where(np.isnan(dots), -np.inf, dots), axis=1)
            keep &= ~((first & (lo > eps)) | (some & (hi < -enter)))
        return keep

    def solve(self) -> None:
        """Dijkstra from every goal node (one call, all pairs)."""
        if self._dist is None:
            self._dist, self._pred = dijkstra(self.graph, directed=True, indices=np.arange(self.m),
                                              return_predecessors=True)

    def distance(self, i: int, j: int) -> float:
        """Graph distance between goals ``i`` and ``j`` (inf when disconnected)."""
        self.solve()
        assert self._dist is not None
        return float(self._dist[i, self.m + j])

    def path(self, i: int, j: int) -> GraphPath | None:
        """The shortest graph path from goal ``i`` to goal ``j``, or None when disconnected."""
        self.solve()
        assert self._dist is not None and self._pred is not None
        d = self._dist[i, self.m + j]
        if not np.isfinite(d):
            return None
        seq = [self.m + j]
        cur = self.m + j
        pred = self._pred[i]
        while cur != i:
            cur = int(pred[cur])
            if cur < 0:
                return None
            seq.append(cur)
        seq.reverse()
        seq[-1] = j                          # report the sink copy as the goal itself
        nodes = np.asarray(seq, dtype=np.int64)
        return GraphPath(nodes=nodes, points=self.nodes[nodes], length=float(d))

    def _walk(self, src: int, node: int) -> list[int]:
        """Nodes of the tree path from goal ``src`` to ``node`` (inclusive, src first)."""
        assert self._pred is not None
        pred = self._pred[src]
        seq = [node]
        cur = node
        while cur != src:
            cur = int(pred[cur])
            if cur < 0:
                return []
            seq.append(cur)
        seq.reverse()
        return seq

    def via_paths(self, i: int, j: int, slack: float = 0.1, max_paths: int = 48) -> list[GraphPath]:
        """Diverse graph paths from goal ``i`` to goal ``j``: the best path through each node.

        For every obstacle node v, d_i(v) + d_j(v) is the length of the shortest path
        forced through v (the graph is symmetric between obstacle nodes, so the tree from
        j read backwards gives the v -> j half). Nodes within ``(1 + slack)`` of the best
        give up to ``max_paths`` distinct paths, shortest first: seeds from other
        homotopy classes that a coarse graph may rank wrongly.
        """
        self.solve()
        assert self._dist is not None
        off = 2 * self.m
        total = self._dist[i, off:] + self._dist[j, off:]
        best = float(np.min(total)) if len(total) else np.inf
        if not np.isfinite(best):
            return []
        cand = np.flatnonzero(total <= best * (1 + slack))
        cand = cand[np.argsort(total[cand], kind="stable")]
        out: list[GraphPath] = []
        seen: set[tuple[int, ...]] = set()
        for v in cand:
            node = int(v) + off
            a = self._walk(i, node)
            b = self._walk(j, node)
            if not a or not b:
                continue
            seq = a + b[::-1][1:]
            seq[-1] = j
            key = tuple(seq[1:-1])
            if key in seen:
                continue
            seen.add(key)
            nodes = np.asarray(seq, dtype=np.int64)
            out.append(GraphPath(nodes=nodes, points=self.nodes[nodes], length=float(total[v])))
            if len(out) >= max_paths:
                break
        return out
