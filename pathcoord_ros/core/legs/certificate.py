"""A leg's certificate: a lower bound of its shortest path, from the discretisation's bound.

A leg's length L (collision-free, so an upper bound) is certified to be within
``gap_bound = L - lower_bound`` of the shortest path by a search over a *relaxed* graph
whose shortest path cannot be longer than the true shortest path P* from p to q:

- its nodes: the two points, every vertex and samples on every obstacle edge inside the
  ellipsoid ``|x p| + |x q| <= L`` (P* bends only on those edges, at points inside it);
  each node stands for the part of its edge nearest to it (half the gaps to its
  neighbours: ``hl`` behind, ``hr`` ahead, radius ``rad`` the larger), so every bend of P*
  *snaps* to a node within its radius;
- its links: every pair whose segment misses the obstacles shrunk by the larger radius of
  its two nodes (a snapped segment stays within that distance of P*'s free segment), that
  passes the tangency filter relaxed by the radii and that a path no longer than L can
  use: so the snapped P* is a path of the graph;
- its path length: the links' lengths, minus at every node the most by which moving the
  node within its part of the edge can shorten the path, to first order. The length is
  convex in the bends' positions, so P*'s length is at least the snapped path's length
  plus the derivative along the edges times the (unknown) moves back to P*'s bends: at a
  sample the derivative is ``e . (u_in - u_out)`` (``e`` the edge's direction, ``u`` the
  unit directions of the two links), at most ``hl`` or ``hr`` of move; at a vertex, along
  any of its edges away from it. Depending on both links, the search runs over directed
  links (a compiled Dijkstra). Since P* is taut, the discount of its snapped path is
  second order in the radii: refining the edges near the bound's own path (``factor``
  parts per interval, ``rounds`` times) closes the gap quickly where the leg goes.

So ``lower_bound`` holds for every collision-free path (up to the world's tolerance), and
the leg is at most ``gap_bound`` longer than the shortest. The search stops as soon as the
bound reaches ``L (1 - gap)``. Its own path (``route``: the bound's cheapest relaxed route)
is where the shortest path probably lies: the caller compensates its edges (a better leg
when that is collision-free and shorter).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..base.termination import NEVER, Termination
from ..world import spatial
from ..world.world import World
from .vgraph import incident_normals, normal_span

_KIND_POINT, _KIND_SAMPLE, _KIND_VERTEX = 0, 1, 2


@njit(cache=True, inline="always")
def _drops(nrm, u, w, tau):
    """The relaxed tangency filter at node ``u``: every incident facet normal has
    ``n . w > tau`` (the link leaves in front of all of them) or every one ``< -tau``."""
    if np.isnan(nrm[u, 0, 0]):
        return False
    lo, hi = normal_span(nrm, u, w)
    return lo > tau or hi < -tau


@njit(cache=True, nogil=True)
def _relaxed_links(nodes, rad, nrm, bound, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount, order,
                   tol, margin, out_a, out_b):
    """Links of the relaxed graph (nodes 0 and 1 are the leg's two points): a pair is
    kept when a path of length <= ``bound`` whose bends lie within ``rad`` of the two nodes
    can use it, when it passes the tangency filter relaxed by the nodes' radii, and when the
    segment enters no obstacle shrunk by the larger radius. Returns the number kept."""
    n = nodes.shape[0]
    dp = np.empty(n)
    dq = np.empty(n)
    for v in range(n):
        s0 = 0.0
        s1 = 0.0
        for x in range(3):
            s0 += (nodes[v, x] - nodes[0, x]) ** 2
            s1 += (nodes[v, x] - nodes[1, x]) ** 2
        dp[v] = np.sqrt(s0) - rad[v]
        dq[v] = np.sqrt(s1) - rad[v]
    p = np.empty(3)
    d = np.empty(3)
    w = np.empty(3)
    mw = np.empty(3)
    stack = np.empty(spatial.STACK, dtype=np.int64)
    row = np.zeros(1, dtype=np.bool_)
    k = 0
    for a in range(n):
        if dp[a] + dq[a] + rad[a] > bound:
            continue
        for b in range(a + 1, n):
            if a == 0 and b == 1:
                continue
            if dp[b] + dq[b] + rad[b] > bound:
                continue
            nd = 0.0
            for x in range(3):
                w[x] = nodes[b, x] - nodes[a, x]
                nd += w[x] * w[x]
            nd = max(np.sqrt(nd), 1e-300)
            short = nd - rad[a] - rad[b]
            if min(dp[a] + dq[b], dp[b] + dq[a]) + max(short, 0.0) > bound:
                continue
            tau = 2.0 if short <= 0 else (rad[a] + rad[b]) / short + 1e-9
            if tau < 1.0:
                for x in range(3):
                    w[x] /= nd
                    mw[x] = -w[x]
                if _drops(nrm, a, w, tau) or _drops(nrm, b, mw, tau):
                    continue
            spatial.canonical(nodes[a], nodes[b], p, d)
            rho = max(rad[a], rad[b])
            j = spatial.segment_first_block(p, d, fn, fo, fstart, alo, ahi, tlo, thi, child, tstart, tcount,
                                            order, tol + rho, margin + rho, stack, False, row)
            if j < 0:
                if k == out_a.shape[0]:
                    return -1                   # out of room: the caller grows the arrays
                out_a[k] = a
                out_b[k] = b
                k += 1
    return k


@njit(cache=True, inline="always")
def _discount(b, uin, uout, kind, edir, hl, hr, vptr, vdir, vr):
    """The most by which the true bend that node ``b`` stands for can shorten the path
    (first order, by the convexity of the length in the bends' positions): the path's
    derivative along the edge times the largest move towards the side it decreases."""
    if kind[b] == 1:
        g = edir[b, 0] * (uin[0] - uout[0]) + edir[b, 1] * (uin[1] - uout[1]) + edir[b, 2] * (uin[2] - uout[2])
        return g * hl[b] if g > 0 else -g * hr[b]
    if kind[b] == 2:
        best = 0.0
        for k in range(vptr[b], vptr[b + 1]):
            g = vdir[k, 0] * (uin[0] - uout[0]) + vdir[k, 1] * (uin[1] - uout[1]) + vdir[k, 2] * (uin[2] - uout[2])
            if -g * vr[k] > best:
                best = -g * vr[k]
        return best
    return 0.0


@njit(cache=True, inline="always")
def _heap_set(hc, hs, where, hn, c, s):
    """Put state ``s`` at cost ``c`` into the indexed heap, or lower its cost there (a
    state popped before is pushed again: the discounted costs need not be monotone)."""
    i = where[s]
    if i < 0:
        i = hn
        hn += 1
    hc[i] = c
    hs[i] = s
    where[s] = i
    while i > 0:
        pa = (i - 1) // 2
        if hc[pa] <= hc[i]:
            break
        hc[pa], hc[i] = hc[i], hc[pa]
        hs[pa], hs[i] = hs[i], hs[pa]
        where[hs[i]] = i
        where[hs[pa]] = pa
        i = pa
    return hn


@njit(cache=True, nogil=True)
def _heap_pop(hc, hs, where, hn):
    """Remove the heap's top (read it from ``hc[0]``, ``hs[0]`` first)."""
    where[hs[0]] = -1
    hn -= 1
    if hn == 0:
        return 0
    hc[0] = hc[hn]
    hs[0] = hs[hn]
    where[hs[0]] = 0
    i = 0
    while True:
        lc = 2 * i + 1
        m = i
        if lc < hn and hc[lc] < hc[m]:
            m = lc
        if lc + 1 < hn and hc[lc + 1] < hc[m]:
            m = lc + 1
        if m == i:
            break
        hc[m], hc[i] = hc[i], hc[m]
        hs[m], hs[i] = hs[i], hs[m]
        where[hs[i]] = i
        where[hs[m]] = m
        i = m
    return hn


@njit(cache=True, nogil=True)
def _link_dijkstra(nodes, ptr, nbr, kind, edir, hl, hr, vptr, vdir, vr, bound):
    """The shortest discounted path from node 0 to node 1 over directed links (states),
    the discount at a node depending on both of its links. Returns (length, last state,
    predecessor states, source node of every state); length inf when none is below bound."""
    n = nodes.shape[0]
    M = nbr.shape[0]
    src = np.empty(M, dtype=np.int64)
    for a in range(n):
        for k in range(ptr[a], ptr[a + 1]):
            src[k] = a
    L = np.empty(M)
    U = np.empty((M, 3))
    pin = np.zeros(M)     # the incoming direction along the end node's edge
    pout = np.zeros(M)    # the outgoing direction along the start node's edge
    for s in range(M):
        a = src[s]
        b = nbr[s]
        ln = 0.0
        for x in range(3):
            U[s, x] = nodes[b, x] - nodes[a, x]
            ln += U[s, x] ** 2
        ln = max(np.sqrt(ln), 1e-300)
        L[s] = ln
        for x in range(3):
            U[s, x] /= ln
        if kind[b] == 1:
            pin[s] = edir[b, 0] * U[s, 0] + edir[b, 1] * U[s, 1] + edir[b, 2] * U[s, 2]
        if kind[a] == 1:
            pout[s] = edir[a, 0] * U[s, 0] + edir[a, 1] * U[s, 1] + edir[a, 2] * U[s, 2]
    dist = np.full(M, np.inf)
    prev = np.full(M, -1, dtype=np.int64)
    # an indexed heap with decrease-key: at most one entry per state (a heap of every
    # relaxation, as lazy deletion keeps, grows with the links' pairs: billions in clutter)
    hc = np.empty(M + 1)
    hs = np.empty(M + 1, dtype=np.int64)
    where = np.full(M, -1, dtype=np.int64)     # the state's heap slot; -1: not in the heap
    hn = 0
    for s in range(ptr[0], ptr[1]):
        dist[s] = L[s]
        hn = _heap_set(hc, hs, where, hn, L[s], s)
    best = np.inf
    best_s = -1
    while hn > 0:
        c = hc[0]
        s = hs[0]
        hn = _heap_pop(hc, hs, where, hn)
        if c >= best or c >= bound:
            break
        b = nbr[s]
        if b == 1:
            best = c
            best_s = s
            continue
        a = src[s]
        kb = kind[b]
        for t in range(ptr[b], ptr[b + 1]):
            cc = nbr[t]
            if cc == a or cc == 0:
                continue
            if kb == 1:
                g = pin[s] - pout[t]
                dsc = g * hl[b] if g > 0 else -g * hr[b]
            elif kb == 2:
                dsc = 0.0
                for k in range(vptr[b], vptr[b + 1]):
                    g = (vdir[k, 0] * (U[s, 0] - U[t, 0]) + vdir[k, 1] * (U[s, 1] - U[t, 1])
                         + vdir[k, 2] * (U[s, 2] - U[t, 2]))
                    if -g * vr[k] > dsc:
                        dsc = -g * vr[k]
            else:
                dsc = 0.0
            nd = c + L[t] - dsc
            if nd < dist[t] and nd < bound:
                dist[t] = nd
                prev[t] = s
                hn = _heap_set(hc, hs, where, hn, nd, t)
    return best, best_s, prev, src


@dataclass
class Certificate:
    """A leg's lower bound (``lower_bound``; the leg's length minus it is ``gap_bound``),
    how it was reached (``rounds`` of refinement, the relaxed graph's ``nodes`` in the last
    round) and the bound's own path in the last round (``route``: its points, then per
    node its edge, parameter and vertex; None when the bound reached its target).
    ``lower_bound`` is -inf (``gap_bound`` inf) when not even the first round fitted in
    :data:`MAX_LINKS`: no certificate."""

    lower_bound: float
    gap_bound: float
    rounds: int
    nodes: int
    route: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None
    time_s: float


class _Samples:
    """The relaxed graph's node parameters on every edge inside the ellipsoid (both ends
    and the samples, sorted), refined where the bound's path goes."""

    def __init__(self, world: World, eids: np.ndarray, k0: int) -> None:
        self.world = world
        self.t = {int(e): np.linspace(0.0, 1.0, k0 + 2) for e in eids}

    def nodes(self, p: np.ndarray, q: np.ndarray) -> dict:
        """The graph's node arrays: the points (0, 1), the vertices, the samples; per node
        its kind, edge direction, half gaps behind and ahead, radius; per vertex its edges'
        directions away from it and half gaps (CSR ``vptr``)."""
        w = self.world
        ev = np.asarray(w.edge_vertex_ids)
        eids = np.fromiter(self.t.keys(), dtype=np.int64, count=len(self.t))
        counts = np.array([len(self.t[int(e)]) for e in eids], dtype=np.int64)
        allt = np.concatenate([self.t[int(e)] for e in eids]) if len(eids) else np.zeros(0)
        e_of = np.repeat(eids, counts)
        start = np.r_[0, np.cumsum(counts)]
        pos = np.arange(len(allt)) - np.repeat(start[:-1], counts)
        ea = np.asarray(w.edge_a)[e_of]
        eb = np.asarray(w.edge_b)[e_of]
        ln = np.linalg.norm(eb - ea, axis=1)
        udir = (eb - ea) / np.maximum(ln, 1e-300)[:, None]
        prev_gap = np.where(pos > 0, allt - np.r_[0.0, allt[:-1]], 0.0) * ln / 2
        nxt = np.r_[allt[1:], 1.0]
        next_gap = np.where(pos < np.repeat(counts - 1, counts), nxt - allt, 0.0) * ln / 2
        interior = (pos > 0) & (pos < np.repeat(counts - 1, counts))
        # vertices: the end entries of each edge, merged per vertex
        endv = np.where(pos == 0, ev[e_of, 0], ev[e_of, 1])
        ends = np.flatnonzero(~interior)
        vids, vinv = np.unique(endv[ends], return_inverse=True)
        nV = len(vids)
        on_edges = ea[interior] + allt[interior, None] * (eb - ea)[interior]
        nodes = np.ascontiguousarray(np.vstack([p[None], q[None], np.asarray(w.vertex_points)[vids], on_edges]))
        n = len(nodes)
        kind = np.r_[0, 0, np.full(nV, 2), np.full(int(interior.sum()), 1)].astype(np.int64)
        edir = np.zeros((n, 3))
        edir[2 + nV:] = udir[interior]
        hl = np.zeros(n)
        hr = np.zeros(n)
        hl[2 + nV:] = prev_gap[interior]
        hr[2 + nV:] = next_gap[interior]
        # per vertex: every incident edge (inside the ellipse) pointing away, with its half gap
        vgap = np.where(pos[ends] == 0, next_gap[ends], prev_gap[ends])
        vd = np.where((pos[ends] == 0)[:, None], udir[ends], -udir[ends])
        o = np.argsort(vinv, kind="stable")
        vdir = np.ascontiguousarray(vd[o])
        vr = vgap[o]
        vcount = np.bincount(vinv, minlength=nV)
        vptr = np.zeros(n + 1, dtype=np.int64)
        vptr[3:3 + nV] = np.cumsum(vcount)
        vptr[3 + nV:] = vptr[2 + nV]
        rad = np.maximum(hl, hr)
        rv = np.zeros(nV)
        np.maximum.at(rv, vinv, vgap)
        rad[2:2 + nV] = rv
        ident = np.r_[np.full(2, -1), -2 - vids, np.flatnonzero(interior)]   # >= 0: entry into allt
        return dict(nodes=nodes, kind=kind, edir=edir, hl=hl, hr=hr, vptr=vptr, vdir=vdir, vr=vr, rad=rad,
                    ident=ident, e_of=e_of, pos=pos, allt=allt, vids=vids, nV=nV)

    def refine(self, g: dict, path: list[int], factor: int = 4) -> None:
        """Split the intervals around the path's nodes into ``factor`` parts each."""
        w = self.world
        ev = np.asarray(w.edge_vertex_ids)
        add: dict[int, list[float]] = {}
        for v in path:
            idn = int(g["ident"][v])
            if idn >= 0:
                e = int(g["e_of"][idn])
                t = g["allt"][idn]
                ts = self.t[e]
                i = int(g["pos"][idn])
                add.setdefault(e, []).extend(np.linspace(ts[i - 1], t, factor + 1)[1:-1])
                add.setdefault(e, []).extend(np.linspace(t, ts[i + 1], factor + 1)[1:-1])
            elif idn <= -2:
                vid = -2 - idn
                for e in w.vertex_edges[vid]:
                    e = int(e)
                    if e in self.t:
                        ts = self.t[e]
                        if int(ev[e, 0]) == vid:
                            add.setdefault(e, []).extend(np.linspace(0.0, ts[1], factor + 1)[1:-1])
                        else:
                            add.setdefault(e, []).extend(np.linspace(ts[-2], 1.0, factor + 1)[1:-1])
        for e, ts in add.items():
            self.t[e] = np.unique(np.r_[self.t[e], ts])


def _normals(world: World, g: dict) -> np.ndarray:
    """Incident facet normals per node of the relaxed graph (a sample: its edge's two
    facets; a vertex: every facet of its obstacle through it; the points: none)."""
    n = len(g["nodes"])
    owner = np.full(n, -1, dtype=np.int64)
    nv = g["nV"]
    owner[2:2 + nv] = np.asarray(world.vertex_owner)[g["vids"]]
    owner[2 + nv:] = np.asarray(world.edge_owner)[g["e_of"][g["ident"][2 + nv:]]]
    return incident_normals(world, g["nodes"], owner)[0]


def _route(g: dict, path: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The points of a relaxed-graph path and, per node, its edge (-1: none), parameter on
    it and vertex id (-1: none): what :func:`.avoidance.seed_sequences` reads."""
    idn = g["ident"][path]
    sample = idn >= 0
    edge = np.where(sample, g["e_of"][np.maximum(idn, 0)], -1)
    t = np.where(sample, g["allt"][np.maximum(idn, 0)], 0.0)
    vertex = np.where(idn <= -2, -2 - idn, -1)
    return g["nodes"][path], edge.astype(np.int64), t, vertex.astype(np.int64)


#: Most relaxed links of one round: the search keeps some 250 bytes per link (both
#: directions and their heap), so a round stays near 500 MB; a round that would need more
#: ends the certificate with the bound of the rounds before (none, when it is the first).
MAX_LINKS = 2_000_000


def _search(world: World, g: dict, length: float, target: float) -> tuple[float, list[int]] | None:
    """One round: the relaxed links and the discounted search; the bound (``target`` when
    no path is below it) and the bound's path (node ids, empty when certified); None when
    the round has more than :data:`MAX_LINKS` links."""
    n = len(g["nodes"])
    # room for the links grows as needed (all n (n - 1) / 2 at once is gigabytes at 20k nodes)
    most = min(n * (n - 1) // 2, MAX_LINKS)
    cap = min(most, 64 * n + 1024)
    nrm = _normals(world, g)
    while True:
        out_a = np.empty(cap, dtype=np.int64)
        out_b = np.empty(cap, dtype=np.int64)
        k = _relaxed_links(g["nodes"], g["rad"], nrm, length, *world._kernel_args, out_a, out_b)
        if k >= 0:
            break
        if cap == most:
            return None
        cap = min(4 * cap, most)
    a, b = out_a[:k], out_b[:k]
    s = np.r_[a, b]
    t = np.r_[b, a]
    o = np.lexsort((t, s))
    s, t = s[o], t[o]
    ptr = np.searchsorted(s, np.arange(n + 1)).astype(np.int64)
    best, end, prev, src = _link_dijkstra(g["nodes"], ptr, np.ascontiguousarray(t), g["kind"], g["edir"],
                                          g["hl"], g["hr"], g["vptr"], g["vdir"], g["vr"], target)
    if end < 0:
        return target, []
    path = []
    st = end
    while st >= 0:
        path.append(int(src[st]))
        st = prev[st]
    return min(best, target), path[::-1] + [1]


def certify(world: World, p: np.ndarray, q: np.ndarray, length: float, sums: np.ndarray, gap: float = 1e-3,
            rounds: int = 8, samples: int = 7, factor: int = 4, stop: Termination = NEVER) -> Certificate:
    """The certified lower bound of the shortest path from ``p`` to ``q`` given a
    collision-free path of ``length`` (module docstring); ``sums``: every edge's
    :func:`.avoidance.ellipse_sums`. Starts from ``samples`` interior samples per edge and
    refines up to ``rounds`` times around the bound's path, until the bound reaches
    ``length (1 - gap)`` or ``stop`` holds (the bound so far is returned: every round's is
    valid)."""
    t0 = time.monotonic()
    p = np.asarray(p, float).reshape(3)
    q = np.asarray(q, float).reshape(3)
    eids = np.flatnonzero(sums <= length * (1 + 1e-9) + world.tol)
    S = _Samples(world, eids, samples)
    target = length * (1 - gap)
    lb = -np.inf
    route = None
    r = n = 0
    for r in range(rounds + 1):
        g = S.nodes(p, q)
        n = len(g["nodes"])
        got = _search(world, g, length, target)
        if got is None:                         # too many links: the bound so far
            route = None
            break
        bound, path = got
        lb = max(lb, bound)
        route = _route(g, path) if path else None
        if not path or r == rounds or stop.should_stop():
            break
        S.refine(g, [v for v in path if v > 1], factor)
    return Certificate(float(lb), float(max(length - lb, 0.0)), r, n, route, time.monotonic() - t0)
