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

import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..base.config import Config
from ..base.termination import NEVER, Termination, incomplete
from ..datastructures import pairmemo
from ..datastructures.pairmemo import PairMemo
from ..world import spatial
from ..world.world import World

_TANGENT_EPS = 1e-9       # the tangency filter's slack on n_f . w
_ENTER_TOLS = 10.0        # a link "enters at once" when its far end lies this x tol below the facets
_CHUNK_SECONDS = 0.05     # target wall time of one compiled chunk of link tests (deadline checks)


@njit(cache=True, inline="always")
def normal_span(nrm, u, w):
    """The least and the largest ``n_f . w`` over node ``u``'s incident facet normals
    ``nrm[u]`` (NaN after the last): (inf, -inf) for a node without normals."""
    lo = np.inf
    hi = -np.inf
    for f in range(nrm.shape[1]):
        if np.isnan(nrm[u, f, 0]):
            break
        v = nrm[u, f, 0] * w[0] + nrm[u, f, 1] * w[1] + nrm[u, f, 2] * w[2]
        lo = min(lo, v)
        hi = max(hi, v)
    return lo, hi


@njit(cache=True, inline="always")
def _tangent_drops(nrm, filt, u, w, enter):
    """Node ``u``'s incident facet normals ``nrm[u]`` (NaN after the last) say that a link
    leaving ``u`` in direction ``w`` cannot lie on a locally shortest path (a necessary
    condition).

    At an obstacle node u with incident facet normals n_f, a link with n_f . w < -enter
    for every f enters the obstacle at once: it is dropped before the exact test, at every
    obstacle node. ``enter`` (the caller's ``_ENTER_TOLS`` x tol / |link|, at least
    ``_TANGENT_EPS``) keeps the links that run along a facet and dip below it by no more
    than the exact test's tolerance: the exact test calls them free. (On a curved obstacle
    of many facets most pairs of its own nodes enter it, and the exact test of each runs
    over all its facets: all pairs of the scan's 4 goals around its hull of 64 facets,
    grown, took 2.9 s with this test on the nodes ``filt`` marks only, 0.6-0.7 s with it
    on every node, the same legs. Among 50 shelves, of 3 M random node pairs it drops 2 M,
    none of them free by the exact test; with ``enter`` = ``_TANGENT_EPS``, 3 026 were.)

    A link leaving in a direction w with n_f . w > 0 for every f (into the open region in
    front of all its facets) forces the other link at u into the obstacle for the path to
    be taut ((w_in + w_out) . n_f <= 0 at a bend): it is dropped at the nodes ``filt``
    marks (those on their obstacle's first facet, as the former padded layout did). Tried
    on every node (and both tests at 1e-9), it changed 3 of the 1 225 legs of 50 goals
    among 50 shelves (two +0.03 %, one -0.27 %): a seeding graph's paths bend at sampled
    nodes, and they use such links where the true bend lies on a sample's neighbour."""
    if np.isnan(nrm[u, 0, 0]):
        return False
    lo, hi = normal_span(nrm, u, w)
    return hi < -enter or (filt[u] and lo > _TANGENT_EPS)


@njit(cache=True, inline="always")
def _outside_focus(dp, dq, a, b, nd, bound):
    """The focus test of a pair (``nd``: its squared length): no path of the two focus
    points through the link ``a``-``b`` is within ``bound`` (checked without a square
    root). One test for the link kernel and the link table's reader, so that both keep
    the same pairs."""
    room = bound - min(dp[a] + dq[b], dp[b] + dq[a])
    return room < 0 or nd > room * room


@njit(cache=True, nogil=True)
def _link_rows(nodes, nrm, filt, owner, gid, NG, off, n_obst, m, r0, r1, dp, dq, bound, fn, fo, fstart, alo, ahi,
               tlo, thi, child, tstart, tcount, order, tol, margin, bits, table, count, out_a, out_b):
    """The fused link test of candidate rows ``r0:r1``: row ``r < n_obst`` pairs obstacle
    node ``off + r`` with every later obstacle node, row ``n_obst + g`` pairs goal ``g``
    with every obstacle node. With a finite ``bound`` (a focused graph), a pair whose
    shortest path through it, ``min(dp[a] + dq[b], dp[b] + dq[a]) + |ab|`` (``dp``, ``dq``:
    the nodes' distances to the two focus points), exceeds ``bound`` is not tested: no path
    of the foci no longer than ``bound`` can use it. A pair is kept when it passes the
    tangency filter and the segment enters no obstacle (the end nodes' own obstacles
    ``owner`` are tried first: they block most links). With global node ids ``gid`` (not
    empty), an obstacle-node pair's answer is looked up in the pair memo ``bits`` /
    ``table`` (ids below ``NG``, :mod:`..datastructures.pairmemo`) and added to it when
    tested (``count[0]`` counts the entries added).
    Writes the kept pairs into ``out_a``/``out_b``, returns their count. (The obstacle that
    blocked the row's previous link is tried next: neighbouring nodes lie on one edge. The
    order of the tests never changes an answer.)"""
    p = np.empty(3)
    d = np.empty(3)
    w = np.empty(3)
    mw = np.empty(3)
    stack = np.empty(spatial.STACK, dtype=np.int64)
    row = np.zeros(1, dtype=np.bool_)
    memo = gid.shape[0] > 0
    dense = bits.shape[0] > 0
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
            if bound < np.inf and _outside_focus(dp, dq, a, b, nd, bound):
                continue
            known = -1
            handle = -1
            ask = memo and r < n_obst
            if ask and dense:                   # a dense memo also knows the tangency drops
                known, handle = pairmemo.look_up(bits, table, gid[a - off], gid[b - off], NG)
            if known < 0:
                nd = max(np.sqrt(nd), 1e-300)
                for x in range(3):
                    w[x] /= nd
                    mw[x] = -w[x]
                enter = max(_TANGENT_EPS, _ENTER_TOLS * tol / nd)
                if _tangent_drops(nrm, filt, a, w, enter) or _tangent_drops(nrm, filt, b, mw, enter):
                    if handle >= 0:
                        pairmemo.store(bits, table, handle, gid[a - off], gid[b - off], NG, False)
                        count[0] += 1
                    continue
                if ask and not dense:           # a hashed one only the pairs tested
                    known, handle = pairmemo.look_up(bits, table, gid[a - off], gid[b - off], NG)
            if known >= 0:                      # the memo's answer
                if known:
                    out_a[k] = a
                    out_b[k] = b
                    k += 1
                continue
            free = _segment_free(nodes, a, b, owner, last, p, d, fn, fo, fstart, alo, ahi, tlo, thi, child,
                                 tstart, tcount, order, tol, margin, stack, row)
            if free >= 0:
                last = free
            if handle >= 0:
                pairmemo.store(bits, table, handle, gid[a - off], gid[b - off], NG, free < 0)
                count[0] += 1
            if free < 0:
                out_a[k] = a
                out_b[k] = b
                k += 1
    return k


@njit(cache=True, inline="always")
def _segment_free(nodes, a, b, owner, last, p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount,
                  order, tol, margin, stack, row):
    """-1 when the segment between nodes ``a`` and ``b`` enters no obstacle, else the
    obstacle that blocks it (the nodes' own obstacles and ``last`` tried first)."""
    spatial.canonical(nodes[a], nodes[b], p, d)
    oa = owner[a]
    ob = owner[b]
    if oa >= 0 and spatial.blocks(p, d, fn, fo, fstart, alo, ahi, oa, tol):
        return oa
    if ob >= 0 and ob != oa and spatial.blocks(p, d, fn, fo, fstart, alo, ahi, ob, tol):
        return ob
    if last >= 0 and last != oa and last != ob and spatial.blocks(p, d, fn, fo, fstart, alo, ahi, last, tol):
        return last
    return spatial.segment_first_block(p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount, order,
                                       tol, margin, stack, False, row)


def _kernel_links(world: World, nodes: np.ndarray, nrm: np.ndarray, filt: np.ndarray, owner: np.ndarray, off: int,
                  n_obst: int, m: int, rows: tuple[int, int], chunk: int, stop: Termination,
                  focus: tuple[np.ndarray, np.ndarray, float] | None = None, memo: PairMemo | None = None,
                  gid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
    """The compiled fused link test (:func:`_link_rows`) over candidate rows ``rows``
    (``[0, n_obst)``: obstacle node ``off + r`` with every later obstacle node;
    ``n_obst + g``: point ``g`` with every obstacle node), in chunks of at most ``chunk``
    pairs sized to take about ``_CHUNK_SECONDS`` each, the stop condition checked between
    them. ``focus`` (p, q, bound): test only the pairs that a path from p to q no longer
    than ``bound`` can use (see :func:`_link_rows`); ``memo`` with ``gid`` (the obstacle
    nodes' ids in it): obstacle-node pairs tested once per memo. Returns the linked pairs
    and whether every row was tested."""
    r, rows_end = rows
    per = np.concatenate([np.arange(n_obst - 1, -1, -1), np.full(m, n_obst)]).astype(np.int64)
    cum = np.r_[0, np.cumsum(per)]
    nodes = np.ascontiguousarray(nodes)
    args = world._kernel_args
    if focus is None:
        dp = dq = np.zeros(len(nodes))
        bound = np.inf
    else:
        dp = np.linalg.norm(nodes - np.asarray(focus[0], float), axis=1)
        dq = np.linalg.norm(nodes - np.asarray(focus[1], float), axis=1)
        bound = float(focus[2])
    ids = np.zeros(0, np.int64) if memo is None or gid is None else np.ascontiguousarray(gid, dtype=np.int64)
    out_a: list[np.ndarray] = []
    out_b: list[np.ndarray] = []
    target = min(chunk, 2_000)                   # pairs in the first chunk; then by its speed
    complete = True
    while r < rows_end:
        if stop.should_stop():
            complete = False
            break
        r1 = int(np.searchsorted(cum, cum[r] + max(target, 1), side="right")) - 1
        r1 = min(max(r1, r + 1), rows_end)
        npairs = int(cum[r1] - cum[r])
        buf_a = np.empty(npairs, dtype=np.int64)
        buf_b = np.empty(npairs, dtype=np.int64)
        t0 = time.monotonic()
        if len(ids):
            with memo.lock:
                memo.reserve(npairs)
                k = _link_rows(nodes, nrm, filt, owner, ids, memo.n, off, n_obst, m, r, r1, dp, dq, bound, *args,
                               memo.bits, memo.table, memo.count, buf_a, buf_b)
        else:
            k = _link_rows(nodes, nrm, filt, owner, ids, 1, off, n_obst, m, r, r1, dp, dq, bound, *args,
                           _NO_BITS, _NO_TABLE, _NO_COUNT, buf_a, buf_b)
        dt = time.monotonic() - t0
        out_a.append(buf_a[:k])
        out_b.append(buf_b[:k])
        if dt > 0:
            target = int(min(chunk, max(1000, npairs * _CHUNK_SECONDS / dt)))
        r = r1
    a = np.concatenate(out_a) if out_a else np.zeros(0, np.int64)
    b = np.concatenate(out_b) if out_b else np.zeros(0, np.int64)
    if world._seams_on and len(a):               # seams enter as the world's separate step
        seam = world.seam_step(nodes[a], nodes[b], np.ones(len(a), dtype=bool))
        a, b = a[~seam], b[~seam]
    return a, b, complete


_NO_BITS = np.zeros(0, dtype=np.uint8)
_NO_REST = np.zeros(0)
_NO_TABLE = np.full(1, pairmemo.EMPTY, dtype=np.int64)
_NO_COUNT = np.zeros(1, dtype=np.int64)


def incident_normals(world: World, nodes: np.ndarray, owners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward normals of the facets that contain each node (row ``u``: its incident
    facets' normals, then NaN), and the nodes at which the tangency filter's "in front of
    every facet" test applies (``filt``: those on their obstacle's first facet, see
    :func:`_tangent_drops`): a vertex node gets every facet of its obstacle through it, an
    edge sample the two facets of its edge.
    The rows are as wide as the most incident facets of a node, not the most facets of an
    obstacle (a hull of hundreds of facets meets three or four at a vertex)."""
    n = len(nodes)
    fn = np.asarray(world.facet_normals, dtype=float)
    fo = np.asarray(world.facet_offsets, dtype=float)
    fs = np.asarray(world.facet_start)
    filt = np.zeros(n, dtype=np.bool_)
    idx = np.flatnonzero(owners >= 0)
    width = int(np.max(np.diff(fs))) if len(fs) > 1 else 0
    if not len(idx) or width == 0:
        return np.full((n, 1, 3), np.nan), filt
    tol = 1e3 * world.tol
    r_all, f_all = [], []
    for c0 in range(0, len(idx), 65536):                  # rows in blocks: (rows, width) at a time
        sub = idx[c0:c0 + 65536]
        own = owners[sub]
        fid = fs[own][:, None] + np.arange(width)[None, :]
        valid = fid < fs[own + 1][:, None]
        fid = np.where(valid, fid, 0)
        slack = np.einsum("nk,nwk->nw", nodes[sub], fn[fid]) - fo[fid]
        inc = valid & (np.abs(slack) <= tol)
        filt[sub] = inc[:, 0]
        r, c = np.nonzero(inc)
        r_all.append(sub[r])
        f_all.append(fid[r, c])
    rr = np.concatenate(r_all)
    ff = np.concatenate(f_all)
    cnt = np.bincount(rr, minlength=n)
    out = np.full((n, max(int(cnt.max()) if len(rr) else 1, 1), 3), np.nan)
    col = np.arange(len(rr)) - np.repeat(np.cumsum(cnt) - cnt, cnt)      # rr is sorted: the place in its row
    out[rr, col] = fn[ff]
    return out, filt


@njit(cache=True, inline="always")
def _steps_to_root(pred, v, root, n):
    """Links from node ``v`` up the predecessor tree ``pred`` to ``root``; -1 when the tree
    does not reach ``v`` (a predecessor -1, or a walk longer than the ``n`` nodes)."""
    steps = 0
    cur = v
    while cur != root:
        cur = pred[cur]
        if cur < 0 or steps >= n:
            return -1
        steps += 1
    return steps


@njit(cache=True, nogil=True)
def _via_walks(pred_i, pred_j, root_i, root_j, cand, max_paths, out, off, keep):
    """The distinct tree paths through the nodes ``cand`` (in that order), at most
    ``max_paths``: point i's tree from its root ``root_i`` down to the node, then point
    j's tree back up to ``root_j`` (the node once). Path ``c`` is written into ``out``
    from ``off[c]`` on (``off[c + 1] = off[c]`` when a tree does not reach the node or
    the path repeats an earlier one); ``keep`` receives the kept candidates' positions.
    Returns (entries used, paths kept); entries -1: ``out`` too small."""
    k = 0
    n = pred_i.shape[0]
    nk = 0
    # open-addressing table of the kept paths' hashes (-1: empty), for the repeats
    size = 1
    while size < 4 * cand.shape[0] + 4:
        size *= 2
    table = np.full(size, -1, dtype=np.int64)
    for c in range(cand.shape[0]):
        off[c] = k
        if nk >= max_paths:
            continue
        v = cand[c]
        la = _steps_to_root(pred_i, v, root_i, n)
        lb = _steps_to_root(pred_j, v, root_j, n) if la >= 0 else -1
        if la < 0 or lb < 0:
            continue
        la += 1
        if k + la + lb > out.shape[0]:
            return -1, nk
        cur = v
        for x in range(la - 1, -1, -1):
            out[k + x] = cur
            if x:
                cur = pred_i[cur]
        cur = v
        for x in range(lb):
            cur = pred_j[cur]
            out[k + la + x] = cur
        m = la + lb
        h = np.uint64(1469598103934665603)
        for x in range(m):
            h = (h ^ np.uint64(out[k + x])) * np.uint64(1099511628211)
        slot = np.int64(h & np.uint64(size - 1))
        dup = False
        while table[slot] >= 0:
            o = table[slot]
            a0, a1 = off[o], off[o + 1]
            if a1 - a0 == m:
                same = True
                for x in range(m):
                    if out[a0 + x] != out[k + x]:
                        same = False
                        break
                if same:
                    dup = True
                    break
            slot = (slot + 1) & (size - 1)
        if dup:
            continue
        table[slot] = c
        keep[nk] = c
        nk += 1
        k += m
        off[c + 1] = k          # provisional (the next candidate's start), for comparisons
    off[cand.shape[0]] = k
    return k, nk


@dataclass(frozen=True)
class VGraphConfig(Config):
    """The seeding visibility graph's parameters (see the parameter table)."""

    SECTION = "vgraph"
    samples_per_edge: int = 7
    min_spacing: float = 0.005
    max_nodes: int = 4000
    via_slack: float = 0.1
    via_paths: int = 48
    prepare_min_legs: int = 3


@dataclass
class GraphPath:
    """One graph path between two points: its nodes (the two points first and last)."""

    nodes: np.ndarray          # (k,) graph node indices, point i first and point j last
    points: np.ndarray         # (k, 3)
    length: float
    edge: np.ndarray | None = None     # (k,) per node: its obstacle edge (-1: a vertex or a point)
    t: np.ndarray | None = None        # (k,) per node: its parameter on that edge
    vertex: np.ndarray | None = None   # (k,) per node: its global vertex id (-1: none)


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
                 stop: Termination = NEVER, chunk: int = 200_000, edges: np.ndarray | None = None,
                 focus: tuple[np.ndarray, np.ndarray, float] | None = None) -> None:
        t0 = time.monotonic()
        self.world = world
        # (p, q, bound): a graph for the paths from p to q no longer than bound only (a
        # single query's): links that no such path can use are left out (and not tested)
        self.focus = focus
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
        rank = np.arange(len(e_loc)) - np.repeat(np.cumsum(ke) - ke, ke)      # 0..k_e-1 per edge
        t_of = (rank + 1) / (ke[e_loc] + 1.0)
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
        self.owner = owners.astype(np.int64)
        self.normals, self.filt = incident_normals(world, self.nodes, self.owner)

        # obstacle-node pairs (i < j), by the compiled fused link test in timed chunks of rows
        a, b, self.complete = _kernel_links(world, self.nodes, self.normals, self.filt, self.owner, 0, n, 0, (0, n),
                                            int(chunk), stop, focus=focus)
        w = np.maximum(np.linalg.norm(self.nodes[a] - self.nodes[b], axis=1), 1e-300)
        adj = csr_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n))
        adj.sort_indices()
        self.adjacency = adj
        self.n_links = len(a)
        self.build_time = time.monotonic() - t0

    def connect(self, points: np.ndarray, stop: Termination = NEVER,
                chunk: int = 200_000) -> VisibilityGraph:
        """The graph with ``points`` (m, 3) linked to every obstacle node each one sees.

        Per point, only links that pass the tangent test at their obstacle end are
        tested exactly (batched, ``m x N`` candidates at most: linear in the graph)."""
        return VisibilityGraph.connected(self, points, stop=stop, chunk=chunk)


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
                 stop: Termination = NEVER, chunk: int = 200_000, min_spacing: float = 0.0,
                 edges: np.ndarray | None = None) -> None:
        og = ObstacleGraph(world, samples_per_edge, min_spacing=min_spacing, stop=stop, chunk=chunk,
                           edges=edges)
        self._setup(og, points, stop, chunk)

    @classmethod
    def connected(cls, og: ObstacleGraph, points: np.ndarray, stop: Termination = NEVER,
                  chunk: int = 200_000) -> VisibilityGraph:
        """``og`` with ``points`` connected (see :meth:`ObstacleGraph.connect`)."""
        self = cls.__new__(cls)
        self._setup(og, points, stop, chunk)
        return self

    def _setup(self, og: ObstacleGraph, points: np.ndarray, stop: Termination, chunk: int) -> None:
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
        # point -> obstacle-node links: the compiled link test's point rows over [points, obstacle nodes]
        both = np.vstack([pts, og.nodes])
        nrm = np.concatenate([np.full((m, og.normals.shape[1], 3), np.nan), og.normals])
        filt = np.r_[np.zeros(m, dtype=np.bool_), og.filt]
        owner = np.r_[np.full(m, -1, np.int64), og.owner]
        a, b, done = _kernel_links(og.world, both, nrm, filt, owner, m, N, m, (N, N + m), int(chunk), stop,
                                   focus=og.focus)
        self.complete = self.complete and done
        o = np.lexsort((b, a))
        la, lv = a[o], b[o] - m                         # sorted by point, then node
        lw = np.maximum(np.linalg.norm(pts[la] - og.nodes[lv], axis=1), 1e-300)
        self.link_point, self.link_node, self.link_length = la, lv, lw
        self.link_ptr = np.searchsorted(la, np.arange(m + 1))
        adj = og.adjacency
        indptr = np.r_[adj.indptr, adj.indptr[-1] + self.link_ptr[1:]]
        self.graph = csr_matrix((np.r_[adj.data, lw], np.r_[adj.indices, lv], indptr), shape=(N + m, N + m))
        self.n_links = og.n_links + len(la)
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
        return GraphPath(nodes=nodes, points=self.nodes[nodes], length=d, edge=self.node_edge[nodes],
                         t=self.node_t[nodes], vertex=self.node_vertex[nodes])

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
        # the distinct paths through the candidates, shortest first (compiled)
        off = np.zeros(len(cand) + 1, dtype=np.int64)
        keep = np.empty(len(cand), dtype=np.int64)
        size = max(64, 16 * len(cand))
        while True:
            flat = np.empty(size, dtype=np.int64)
            used, nk = _via_walks(self._pred[i], self._pred[j], N + i, N + j, cand, int(max_paths), flat, off, keep)
            if used >= 0:
                break
            size *= 4
        out: list[GraphPath] = []
        bounds = off.tolist()
        ids = flat[:used]
        pts = self.nodes[ids]
        ne, nt, nv = self.node_edge[ids], self.node_t[ids], self.node_vertex[ids]
        lengths = total[cand[keep[:nk]]].tolist()
        for c, length in zip(keep[:nk].tolist(), lengths):
            a, b = bounds[c], bounds[c + 1]
            out.append(GraphPath(nodes=flat[a:b], points=pts[a:b], length=length, edge=ne[a:b], t=nt[a:b],
                                 vertex=nv[a:b]))
        return out


@njit(cache=True, nogil=True)
def _dijkstra(indptr, indices, weights, src, rest, cutoff):
    """Distances and predecessors (-9999 where none) from node ``src`` over a CSR graph
    (binary heap, lazy deletion): the search of a leg's own small graph, without the
    per-call overhead of building a sparse matrix.

    ``rest`` (per node, a lower bound on its distance to the leg's other end; empty: no
    pruning) and ``cutoff``: a node whose distance plus ``rest`` exceeds ``cutoff`` is
    not reached (left at inf). Every node within it keeps its exact distance and
    predecessor: its shortest path runs through nodes within the cutoff (the triangle
    inequality), and a pruned node cannot tie with it."""
    n = indptr.shape[0] - 1
    prune = rest.shape[0] > 0
    dist = np.full(n, np.inf)
    pred = np.full(n, -9999, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    cap = indices.shape[0] + 16
    hc = np.empty(cap)
    hs = np.empty(cap, dtype=np.int64)
    dist[src] = 0.0
    hc[0] = 0.0
    hs[0] = src
    hn = 1
    while hn > 0:
        c = hc[0]
        u = hs[0]
        hn -= 1
        hc[0] = hc[hn]
        hs[0] = hs[hn]
        i = 0
        while True:
            lc = 2 * i + 1
            mm = i
            if lc < hn and hc[lc] < hc[mm]:
                mm = lc
            if lc + 1 < hn and hc[lc + 1] < hc[mm]:
                mm = lc + 1
            if mm == i:
                break
            hc[mm], hc[i] = hc[i], hc[mm]
            hs[mm], hs[i] = hs[i], hs[mm]
            i = mm
        if done[u]:
            continue
        done[u] = True
        for t in range(indptr[u], indptr[u + 1]):
            v = indices[t]
            nd = c + weights[t]
            if nd < dist[v]:
                if prune and nd + rest[v] > cutoff:
                    continue
                dist[v] = nd
                pred[v] = u
                if hn >= cap:
                    hc2 = np.empty(2 * cap)
                    hs2 = np.empty(2 * cap, dtype=np.int64)
                    hc2[:hn] = hc[:hn]
                    hs2[:hn] = hs[:hn]
                    hc = hc2
                    hs = hs2
                    cap *= 2
                j = hn
                hc[j] = nd
                hs[j] = v
                hn += 1
                while j > 0:
                    pa = (j - 1) // 2
                    if hc[pa] <= hc[j]:
                        break
                    hc[pa], hc[j] = hc[j], hc[pa]
                    hs[pa], hs[j] = hs[j], hs[pa]
                    j = pa
    return dist, pred


@njit(cache=True, nogil=True)
def _csr(src, dst, wt, n):
    """The CSR arrays (indptr, indices, weights) of the links ``src[k] -> dst[k]`` over
    ``n`` nodes, each node's links in their given order (a stable counting sort)."""
    indptr = np.zeros(n + 1, dtype=np.int64)
    for k in range(src.shape[0]):
        indptr[src[k] + 1] += 1
    for u in range(n):
        indptr[u + 1] += indptr[u]
    fill = indptr[:-1].copy()
    indices = np.empty(src.shape[0], dtype=np.int64)
    weights = np.empty(src.shape[0])
    for k in range(src.shape[0]):
        at = fill[src[k]]
        indices[at] = dst[k]
        weights[at] = wt[k]
        fill[src[k]] += 1
    return indptr, indices, weights


@njit(cache=True, nogil=True)
def _table_rows(indptr, indices, ids, pos, nodes, off, dp, dq, bound, out_a, out_b):
    """The links among the nodes ``ids`` (``pos``: a scene node's place in ``ids``, -1
    when absent) read from the scene's link table (CSR ``indptr``/``indices`` over scene
    node ids), focused as :func:`_link_rows` focuses them (the same test on the same
    values) and in its order: row by row, each row's partners in ascending place. Writes
    them (as places ``off + ...`` in ``nodes``) into ``out_a``/``out_b``, returns their
    count."""
    k = 0
    row = np.empty(ids.shape[0], dtype=np.int64)
    for la in range(ids.shape[0]):
        g = ids[la]
        a = off + la
        c = 0
        for t in range(indptr[g], indptr[g + 1]):
            lb = pos[indices[t]]
            if lb <= la:
                continue
            b = off + lb
            if bound < np.inf:
                nd = 0.0
                for x in range(3):
                    w = nodes[b, x] - nodes[a, x]
                    nd += w * w
                if _outside_focus(dp, dq, a, b, nd, bound):
                    continue
            row[c] = lb
            c += 1
        part = np.sort(row[:c])
        for x in range(c):
            out_a[k] = a
            out_b[k] = off + part[x]
            k += 1
    return k


@njit(cache=True, inline="always")
def _length(nodes, u, v):
    """|nodes[u] - nodes[v]|, at least 1e-300 (the same sums as ``np.linalg.norm``)."""
    d0 = nodes[u, 0] - nodes[v, 0]
    d1 = nodes[u, 1] - nodes[v, 1]
    d2 = nodes[u, 2] - nodes[v, 2]
    return max(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-300)


@njit(cache=True, nogil=True)
def _assemble(a, b, m, N, nodes):
    """A leg graph's arrays from its link test's pairs ``a``/``b`` (in the kernel's layout:
    the ``m`` points first, then the ``N`` obstacle nodes; a point's pairs have the point
    as ``a``). ``nodes``: the graph's layout, obstacle nodes then points. Returns the
    points' links (point, node, length; grouped by point in their given order, which is
    the node order, and ``link_ptr``), the CSR (obstacle links both ways, then each point's
    out-links) and the number of obstacle links."""
    n_pt = 0
    for k in range(a.shape[0]):
        if a[k] < m:
            n_pt += 1
    n_ob = a.shape[0] - n_pt
    src = np.empty(2 * n_ob + n_pt, dtype=np.int64)
    dst = np.empty(2 * n_ob + n_pt, dtype=np.int64)
    wt = np.empty(2 * n_ob + n_pt)
    link_ptr = np.zeros(m + 1, dtype=np.int64)
    for k in range(a.shape[0]):
        if a[k] < m:
            link_ptr[a[k] + 1] += 1
    for g in range(m):
        link_ptr[g + 1] += link_ptr[g]
    fill = link_ptr[:-1].copy()
    la = np.empty(n_pt, dtype=np.int64)
    lv = np.empty(n_pt, dtype=np.int64)
    lw = np.empty(n_pt)
    o = 0
    for k in range(a.shape[0]):
        if a[k] < m:
            at = fill[a[k]]
            fill[a[k]] += 1
            la[at] = a[k]
            lv[at] = b[k] - m
            lw[at] = _length(nodes, N + a[k], b[k] - m)
        else:
            u, v = a[k] - m, b[k] - m
            src[o], dst[o], src[n_ob + o], dst[n_ob + o] = u, v, v, u
            wt[o] = wt[n_ob + o] = _length(nodes, u, v)
            o += 1
    src[2 * n_ob:] = la + N
    dst[2 * n_ob:] = lv
    wt[2 * n_ob:] = lw
    indptr, indices, weights = _csr(src, dst, wt, N + m)
    return la, lv, lw, link_ptr, indptr, indices, weights, n_ob


class SceneNodes:
    """Every obstacle node a leg's graph can pick, with one id per node for the scene.

    The nodes of :class:`ObstacleGraph` over every edge (the free vertices, then ``k``
    interior samples per edge: ``min(k, floor(l / min_spacing))`` with a minimum spacing,
    else ``k`` on every edge however short), their edges, parameters, owners and incident
    facet normals, built once per scene and sampling in O(edges); and the pair memo of
    the link tests made between them (:class:`..datastructures.pairmemo.PairMemo`), so
    that a link shared by the graphs of several legs is tested once. Memory: about 200
    bytes per node, plus the memo (two bits per pair of nodes up to 32 000 nodes, of which
    only the pages written are backed; beyond, a hash set of at most ``max_links``
    answers, 16 bytes each)."""

    def __init__(self, world: World, samples_per_edge: int, min_spacing: float = 0.0,
                 max_links: int = 1 << 22) -> None:
        self.world = world
        k = self.samples_per_edge = max(int(samples_per_edge), 0)
        vids = np.flatnonzero(np.asarray(world.vertex_free))
        ea = np.asarray(world.edge_a, dtype=float).reshape(-1, 3)
        eb = np.asarray(world.edge_b, dtype=float).reshape(-1, 3)
        ln = np.linalg.norm(eb - ea, axis=1)
        ke = (np.minimum(np.floor(ln / min_spacing), k) if min_spacing > 0 else np.full(len(ea), k)).astype(np.int64)
        nv = self.n_vertex_nodes = len(vids)
        self.edge_first = nv + np.r_[0, np.cumsum(ke)].astype(np.int64)     # edge e: ids edge_first[e] .. [e + 1]
        e_of = np.repeat(np.arange(len(ea)), ke)
        rank = np.arange(len(e_of)) - np.repeat(self.edge_first[:-1] - nv, ke)
        t_of = (rank + 1) / (ke[e_of] + 1.0)
        self.nodes = np.ascontiguousarray(np.vstack([np.asarray(world.vertex_points, float).reshape(-1, 3)[vids],
                                                     ea[e_of] + t_of[:, None] * (eb - ea)[e_of]]).reshape(-1, 3))
        n = self.n = len(self.nodes)
        self.vertex_node = np.full(len(np.asarray(world.vertex_free)), -1, dtype=np.int64)
        self.vertex_node[vids] = np.arange(nv)
        self.node_edge = np.r_[np.full(nv, -1), e_of].astype(np.int64)
        self.node_t = np.r_[np.zeros(nv), t_of]
        self.node_vertex = np.r_[vids, np.full(len(e_of), -1)].astype(np.int64)
        self.owner = np.r_[np.asarray(world.vertex_owner)[vids], np.asarray(world.edge_owner)[e_of]].astype(np.int64)
        self.normals, self.filt = incident_normals(world, self.nodes, self.owner)
        self.memo = PairMemo(n, max_links)
        self._no_table()

    _TABLE_STATE = ("table", "_graph_seconds", "_test_seconds", "_table_lock")

    def _no_table(self) -> None:
        self.table: tuple[np.ndarray, np.ndarray] | None = None
        self._graph_seconds: deque[float] = deque(maxlen=16)   # the last leg graphs' link times
        self._test_seconds = np.inf     # the least link time per new memo entry seen
        self._table_lock = threading.Lock()

    def __getstate__(self) -> dict:
        # a worker process builds its own link table (a cache, as the memo is)
        return {k: v for k, v in self.__dict__.items() if k not in self._TABLE_STATE}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._no_table()

    def note_graph(self, seconds: float, new_entries: int) -> None:
        """Account one leg graph's link step: its time and the memo entries it added."""
        self._graph_seconds.append(float(seconds))
        if new_entries > 0:
            self._test_seconds = min(self._test_seconds, seconds / new_entries)

    def link_table(self, upcoming: int, stop: Termination = NEVER) -> tuple[np.ndarray, np.ndarray] | None:
        """The scene's whole link table (CSR ``indptr``, ``indices`` over the node ids:
        every link that passes the tangency filter and enters no obstacle), or None while
        it is not worth building.

        A leg's graph over N nodes looks at N (N - 1) / 2 pairs, however many of them the
        memo knows; with the table it reads only its own nodes' links. The table is built
        (once, with a dense memo, whose answers it completes) when the ``upcoming`` leg
        graphs of the caller would spend longer on their links, at the recent graphs'
        pace, than testing the pairs the memo does not know yet, at the least time per test
        seen (an over-estimate: it includes the looking). A single query in a big scene
        never pays for the table; a plan of all pairs does, early. Never in a scene of more
        than :data:`TABLE_MAX_PAIRS` node pairs: the table holds up to one link per pair
        (16 bytes each, twice while it is built), so its memory is bounded by that."""
        if (self.table is not None or not self.memo.dense or len(self._graph_seconds) < 4
                or self.n * (self.n - 1) // 2 > TABLE_MAX_PAIRS):
            return self.table
        rent = float(np.mean(self._graph_seconds)) * upcoming
        if rent < self._test_seconds * (self.n * (self.n - 1) // 2 - len(self.memo)):
            return None
        return self.build_table(stop)

    def build_table(self, stop: Termination = NEVER) -> tuple[np.ndarray, np.ndarray] | None:
        """Build the link table now (see :meth:`link_table`; None when ``stop`` ends it
        first: nothing is kept but the memo's answers)."""
        with self._table_lock:
            if self.table is None:
                a, b, complete = _kernel_links(self.world, self.nodes, self.normals, self.filt, self.owner, 0,
                                               self.n, 0, (0, self.n), 200_000, stop, memo=self.memo,
                                               gid=np.arange(self.n))
                if complete:
                    indptr, indices, _ = _csr(np.r_[a, b], np.r_[b, a], np.zeros(2 * len(a)), self.n)
                    self.table = (indptr, indices)
        return self.table

    @property
    def n_links(self) -> int:
        """Link tests remembered by the memo (the pair statistics' ``graph_links``)."""
        return len(self.memo)

    def local(self, edges: np.ndarray, samples: bool = True) -> np.ndarray:
        """The ids of the nodes on ``edges``: their free end vertices (sorted), then their
        samples (edge by edge) unless ``samples`` is False (a vertices-only graph)."""
        edges = np.asarray(edges, dtype=np.int64)
        vn = self.vertex_node[np.asarray(self.world.edge_vertex_ids)[edges].ravel()]
        vn = np.unique(vn[vn >= 0])
        if not samples or not len(edges):
            return vn
        lo, hi = self.edge_first[edges], self.edge_first[edges + 1]
        cnt = hi - lo
        sn = np.repeat(lo, cnt) + (np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt))
        return np.r_[vn, sn].astype(np.int64)


class LegGraph(VisibilityGraph):
    """The seeding graph of one leg from ``p`` to ``q``: the scene's nodes ``ids``
    (:class:`SceneNodes`) with the two points, linked where a path of the two points no
    longer than ``focus_bound`` can use the link (tested through the scene's pair memo),
    searched from both points by a compiled Dijkstra. The same graph as a focused
    :class:`ObstacleGraph` over the same nodes connected to the points, at a cost that
    grows with the leg's own nodes, not the scene's; the :class:`VisibilityGraph` queries
    (``distance``, ``path``, ``via_paths``) work on it.

    ``prune``: each point's search leaves out the nodes whose distance from it plus their
    straight distance to the other point exceeds ``focus_bound`` (they stay at inf). The
    distances and predecessors of every other node are the same, so are :meth:`via_paths`
    and every :meth:`distance` within the bound; a distance beyond it becomes inf.
    ``upcoming``: how many leg graphs the caller is about to build, counting this one
    (:meth:`SceneNodes.link_table` weighs them against the scene's link table)."""

    def __init__(self, sn: SceneNodes, p: np.ndarray, q: np.ndarray, ids: np.ndarray, focus_bound: float,
                 stop: Termination = NEVER, chunk: int = 200_000, prune: bool = False, upcoming: int = 1) -> None:
        t0 = time.monotonic()
        world = sn.world
        pts = np.vstack([np.asarray(p, float).reshape(3), np.asarray(q, float).reshape(3)])
        # a node whose detour |p v| + |v q| exceeds the bound has no link a path within it
        # can use (every link from it fails the focus): left out, the graph is the same
        ids = np.asarray(ids, dtype=np.int64)
        x = sn.nodes[ids]
        ids = ids[np.linalg.norm(x - pts[0], axis=1) + np.linalg.norm(x - pts[1], axis=1) <= focus_bound]
        N = len(ids)
        self.world = world
        self.obstacle_graph = None
        self.samples_per_edge = sn.samples_per_edge
        self.m = m = 2
        self.n_obstacle_nodes = N
        self.nodes = np.ascontiguousarray(np.vstack([sn.nodes[ids], pts]))
        self.node_edge = np.r_[sn.node_edge[ids], -1, -1]
        self.node_vertex = np.r_[sn.node_vertex[ids], -1, -1]
        self.node_t = np.r_[sn.node_t[ids], 0.0, 0.0]
        # the link kernel's layout: the points first, then the obstacle nodes (from m on)
        both = np.ascontiguousarray(np.vstack([pts, sn.nodes[ids]]))
        nrm = np.concatenate([np.full((m, sn.normals.shape[1], 3), np.nan), sn.normals[ids]])
        filt = np.r_[np.zeros(m, dtype=np.bool_), sn.filt[ids]]
        owner = np.r_[np.full(m, -1, dtype=np.int64), sn.owner[ids]]
        focus = (pts[0], pts[1], float(focus_bound))
        table = sn.link_table(upcoming, stop)
        if table is None:
            t1, known = time.monotonic(), len(sn.memo)
            a, b, self.complete = _kernel_links(world, both, nrm, filt, owner, m, N, m, (0, N + m), chunk, stop,
                                                focus=focus, memo=sn.memo, gid=ids)
            sn.note_graph(time.monotonic() - t1, len(sn.memo) - known)
        else:                                           # the obstacle links read, the points' tested
            ta, tb = _read_table(table, ids, sn.n, both, m, focus)
            a, b, self.complete = _kernel_links(world, both, nrm, filt, owner, m, N, m, (N, N + m), chunk, stop,
                                                focus=focus)
            a, b = np.r_[ta, a], np.r_[tb, b]
        (self.link_point, self.link_node, self.link_length, self.link_ptr, self._indptr, self._indices,
         self._weights, n_obstacle_links) = _assemble(a, b, m, N, self.nodes)
        self.n_links = n_obstacle_links + len(self.link_point)
        self.cutoff = float(focus_bound) if prune else np.inf
        self.build_time = time.monotonic() - t0
        self._dist: dict[int, np.ndarray] = {}
        self._pred: dict[int, np.ndarray] = {}

    def solve(self, sources: np.ndarray | list[int] | None = None) -> None:
        """Dijkstra from the points ``sources`` (default: both), compiled."""
        for s in range(self.m) if sources is None else sources:
            s = int(s)
            if s not in self._dist:
                rest = (np.linalg.norm(self.nodes - self.nodes[self.n_obstacle_nodes + 1 - s], axis=1)
                        if np.isfinite(self.cutoff) else _NO_REST)
                self._dist[s], self._pred[s] = _dijkstra(self._indptr, self._indices, self._weights,
                                                         self.n_obstacle_nodes + s, rest, self.cutoff)


def _read_table(table: tuple[np.ndarray, np.ndarray], ids: np.ndarray, n: int, both: np.ndarray, off: int,
                focus: tuple[np.ndarray, np.ndarray, float]) -> tuple[np.ndarray, np.ndarray]:
    """The obstacle links of a leg's graph over the scene nodes ``ids`` (at ``off`` on in
    ``both``), read from the scene's link table (:func:`_table_rows`): the same links in
    the same order as the link test of :func:`_kernel_links` would give."""
    indptr, indices = table
    pos = np.full(n, -1, dtype=np.int64)
    pos[ids] = np.arange(len(ids))
    dp = np.linalg.norm(both - np.asarray(focus[0], float), axis=1)
    dq = np.linalg.norm(both - np.asarray(focus[1], float), axis=1)
    size = int((indptr[ids + 1] - indptr[ids]).sum())
    out_a = np.empty(size, dtype=np.int64)
    out_b = np.empty(size, dtype=np.int64)
    k = _table_rows(indptr, indices, ids, pos, both, off, dp, dq, float(focus[2]), out_a, out_b)
    return out_a[:k], out_b[:k]


#: The most node pairs a scene may have for its whole link table to be built (4 000 nodes;
#: at most about 0.5 GB while it is built, when every pair is a link).
TABLE_MAX_PAIRS = 8_000_000

#: Narrow ellipsoids the vertices-only bound is tried in before the first wide one (1.25):
#: a path found in one of them no longer than its ``f |p q|`` is the shortest path of the
#: wide graph too (that path lies inside the narrow ellipsoid, its links pass the narrow
#: focus, and the narrow graph is part of the wide one), so the bound, and the leg, are
#: the same; in big clutter the narrow graphs have a small part of the wide one's nodes.
_NARROW = (1.02, 1.06, 1.12)


def _bound_tries():
    """The ellipsoid factors f of the vertices-only bound, in order, each with whether it
    is a narrow try (accepted only with a path no longer than f |pq|; a wide one with any
    path): the narrow ones, then 1.25 growing by 1.5x."""
    for f in _NARROW:
        yield f, True
    f = 1.25
    while True:
        yield f, False
        f *= 1.5


def leg_graph(sn: SceneNodes, p: np.ndarray, q: np.ndarray, sums: np.ndarray, via_slack: float,
              max_nodes: int, stop: Termination = NEVER, upcoming: int = 1) -> tuple[LegGraph, float]:
    """The seeding graph of the leg from ``p`` to ``q`` (``sums``: every edge's
    :func:`.avoidance.ellipse_sums`), and the bound it was built from.

    A vertices-only graph over the edges inside the ellipsoid ``|p x| + |x q| <= f |p q|``
    (f = 1.25 after the narrow tries of ``_NARROW``, growing by 1.5x until p and q connect
    or every edge is inside; its links
    only where a path no longer than ``f |p q|`` can use them) gives a feasible path, whose
    length L bounds the leg; the graph is then built over the nodes of the edges inside the
    ellipsoid of L (no path no longer than L bends on another edge), its links where a path
    no longer than the via seeds' limit ``L (1 + via_slack)`` can use them. With more than
    ``max_nodes`` nodes the edges' samples are thinned (the vertices kept). Both graphs
    test their links through the scene's pair memo, or read them from its link table
    (``upcoming``: the legs the caller is about to plan, counting this one)."""
    world = sn.world
    tol = world.tol
    straight = float(np.linalg.norm(np.asarray(q, float) - np.asarray(p, float)))
    n_edges = len(sums)
    for f, narrow in _bound_tries():
        edges = np.flatnonzero(sums <= f * straight + tol)
        g0 = LegGraph(sn, p, q, sn.local(edges, samples=False), f * straight * (1 + 1e-9) + 4 * tol, stop=stop,
                      upcoming=2 * upcoming)
        if not g0.complete:
            incomplete(stop, "while bounding a leg by a vertices-only graph")
        bound = g0.distance(0, 1)
        if len(edges) == n_edges or (bound <= f * straight + tol if narrow else np.isfinite(bound)):
            break
    if not np.isfinite(bound):
        return g0, bound
    edges = np.flatnonzero(sums <= bound * (1 + 1e-9) + tol)
    ids = sn.local(edges)
    if len(ids) > max_nodes:                        # thin the samples evenly, keep the vertices
        nv = int(np.count_nonzero(ids < sn.n_vertex_nodes))
        keep = max(max_nodes - nv, 0)
        samp = ids[nv:]
        ids = np.r_[ids[:nv], samp[np.linspace(0, len(samp) - 1, keep).astype(np.int64)] if keep else samp[:0]]
    g = LegGraph(sn, p, q, ids, bound * (1 + via_slack) * (1 + 1e-9) + 4 * tol, stop=stop, prune=True,
                 upcoming=2 * upcoming - 1)
    if not g.complete:
        incomplete(stop, "while building the seeding visibility graph of a leg")
    return g, bound
