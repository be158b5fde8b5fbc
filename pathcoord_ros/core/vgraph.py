"""A visibility graph over obstacle edge points, used to seed the MGA.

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
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from . import spatial
from .world import World

_TANGENT_EPS = 1e-9       # the tangency filter's slack on n_f . w
_CHUNK_SECONDS = 0.05     # target wall time of one compiled chunk of link tests (deadline checks)


@njit(cache=True)
def _tangent_drops(nrm, u, w):
    """Node ``u``'s incident facet normals ``nrm[u]`` (NaN padded) say that a link leaving
    ``u`` in direction ``w`` cannot lie on a locally shortest path (a necessary condition).

    At an obstacle node u with incident facet normals n_f, a link leaving in a direction
    w with n_f . w > 0 for every f (into the open region in front of all its facets)
    forces the other link at u into the obstacle for the path to be taut
    ((w_in + w_out) . n_f <= 0 at a bend), and a link with n_f . w < 0 for every f enters
    the obstacle at once: both are dropped before the exact test. (As before, a node whose
    first facet slot is empty is not filtered.)"""
    if np.isnan(nrm[u, 0, 0]):
        return False
    lo = np.inf
    hi = -np.inf
    for f in range(nrm.shape[1]):
        if np.isnan(nrm[u, f, 0]):
            continue
        v = nrm[u, f, 0] * w[0] + nrm[u, f, 1] * w[1] + nrm[u, f, 2] * w[2]
        lo = min(lo, v)
        hi = max(hi, v)
    return lo > _TANGENT_EPS or hi < -_TANGENT_EPS


@njit(cache=True, nogil=True)
def _link_rows(nodes, nrm, owner, off, n_obst, m, r0, r1, fn, fo, fstart, alo, ahi, tlo, thi, child,
               tstart, tcount, order, tol, margin, out_a, out_b):
    """The fused link test of candidate rows ``r0:r1``: row ``r < n_obst`` pairs obstacle
    node ``off + r`` with every later obstacle node, row ``n_obst + g`` pairs goal ``g``
    with every obstacle node. A pair is kept when it passes the tangency filter and the
    segment enters no obstacle (the end nodes' own obstacles ``owner`` are tried first:
    they block most links). Writes the kept pairs into ``out_a``/``out_b``, returns their
    count. (The obstacle that blocked the row's previous link is tried next: neighbouring
    nodes lie on one edge. The order of the tests never changes an answer.)"""
    p = np.empty(3)
    d = np.empty(3)
    w = np.empty(3)
    mw = np.empty(3)
    stack = np.empty(spatial.STACK, dtype=np.int64)
    row = np.zeros(1, dtype=np.bool_)
    k = 0
    for r in range(r0, r1):
        last = -1
        if r < n_obst:
            a = off + r
            b0 = a + 1
        else:
            a = r - n_obst
            b0 = off
        for b in range(b0, off + n_obst):
            nd = 0.0
            for x in range(3):
                w[x] = nodes[b, x] - nodes[a, x]
                nd += w[x] * w[x]
            nd = max(np.sqrt(nd), 1e-300)
            for x in range(3):
                w[x] /= nd
                mw[x] = -w[x]
            if _tangent_drops(nrm, a, w) or _tangent_drops(nrm, b, mw):
                continue
            spatial.canonical(nodes[a], nodes[b], p, d)
            oa = owner[a]
            ob = owner[b]
            if oa >= 0 and spatial.blocks(p, d, fn, fo, fstart, alo, ahi, oa, tol):
                continue
            if ob >= 0 and ob != oa and spatial.blocks(p, d, fn, fo, fstart, alo, ahi, ob, tol):
                continue
            if last >= 0 and last != oa and last != ob and spatial.blocks(p, d, fn, fo, fstart, alo, ahi,
                                                                          last, tol):
                continue
            j = spatial.segment_first_block(p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart,
                                            tcount, order, tol, margin, stack, False, row)
            if j >= 0:
                last = j
            else:
                out_a[k] = a
                out_b[k] = b
                k += 1
    return k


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
                 deadline: float | None = None, chunk: int = 200_000, min_spacing: float = 0.0,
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
        rank = np.arange(len(e_loc)) - np.repeat(np.cumsum(ke) - ke, ke)      # 0..k_e-1 per edge
        t_of = (rank + 1) / (ke[e_loc] + 1.0)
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

        # Obstacle-node pairs (i < j) and goal-obstacle pairs, tested by the compiled fused
        # link test in chunks of rows, the deadline checked between chunks.
        self.complete = True
        nrm = self._incident_normals(world, vids, e_of)             # (N, F, 3), NaN padded
        a, b = self._links(world, nrm, n_obst, int(chunk), deadline)

        w = np.maximum(np.linalg.norm(self.nodes[a] - self.nodes[b], axis=1), 1e-300)
        is_goal = a < m                      # goal (source copy) -> obstacle node
        rows = np.concatenate([a, b[~is_goal], b[is_goal]])
        cols = np.concatenate([b, a[~is_goal], a[is_goal] + m])   # obstacle -> sink copy
        ww = np.concatenate([w, w[~is_goal], w[is_goal]])
        self.graph = coo_matrix((ww, (rows, cols)), shape=(n, n)).tocsr()
        self.n_links = len(a)
        self.build_time = time.monotonic() - t0
        self._dist: np.ndarray | None = None
        self._pred: np.ndarray | None = None

    def _links(self, world: World, nrm: np.ndarray, n_obst: int, chunk: int,
               deadline: float | None) -> tuple[np.ndarray, np.ndarray]:
        """Node pairs joined by a link, in the order obstacle pairs (i < j) then goal pairs.

        Chunks hold at most ``chunk`` candidate pairs and are sized to take about
        ``_CHUNK_SECONDS`` each, so a deadline is seen within a chunk's time."""
        m = self.m
        off = 2 * m
        rows = n_obst + (m if n_obst else 0)
        # candidate pairs per row: n_obst - 1 - r for obstacle rows, n_obst for goal rows
        per = np.concatenate([np.arange(n_obst - 1, -1, -1), np.full(rows - n_obst, n_obst)]).astype(np.int64)
        cum = np.r_[0, np.cumsum(per)]
        nodes = np.ascontiguousarray(self.nodes)
        args = world._kernel_args
        out_a: list[np.ndarray] = []
        out_b: list[np.ndarray] = []
        target = min(chunk, 2_000)                   # pairs in the first chunk; then by its speed
        r = 0
        while r < rows:
            if deadline is not None and time.monotonic() > deadline:
                self.complete = False
                break
            r1 = int(np.searchsorted(cum, cum[r] + max(target, 1), side="right")) - 1
            r1 = min(max(r1, r + 1), rows)
            npairs = int(cum[r1] - cum[r])
            buf_a = np.empty(npairs, dtype=np.int64)
            buf_b = np.empty(npairs, dtype=np.int64)
            t0 = time.monotonic()
            k = _link_rows(nodes, nrm, self._owner, off, n_obst, m, r, r1, *args, buf_a, buf_b)
            dt = time.monotonic() - t0
            out_a.append(buf_a[:k])
            out_b.append(buf_b[:k])
            if dt > 0:
                target = int(min(chunk, max(1000, npairs * _CHUNK_SECONDS / dt)))
            r = r1
        a = np.concatenate(out_a) if out_a else np.zeros(0, np.int64)
        b = np.concatenate(out_b) if out_b else np.zeros(0, np.int64)
        if world._seams_on and len(a):               # seams enter as the world's separate step
            seam = world.seam_step(self.nodes[a], self.nodes[b], np.ones(len(a), dtype=bool))
            a, b = a[~seam], b[~seam]
        return a, b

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
        self._owner = owners                     # obstacle of each node (-1: a goal)
        width = int(np.max(np.diff(fs))) if len(fs) > 1 else 0
        out = np.full((n, max(width, 1), 3), np.nan)
        tol = 1e3 * world.tol
        idx = np.flatnonzero(owners >= 0)
        if not len(idx) or width == 0:
            return out
        own = owners[idx]
        fid = fs[own][:, None] + np.arange(width)[None, :]          # (N', W) facet ids, padded
        valid = fid < fs[own + 1][:, None]
        fid = np.where(valid, fid, 0)
        slack = np.einsum("nk,nwk->nw", self.nodes[idx], fn[fid]) - fo[fid]
        r, c = np.nonzero(valid & (np.abs(slack) <= tol))
        out[idx[r], c] = fn[fid[r, c]]
        return out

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
