"""The modified Genetic Algorithm (MGA) of the paper's section 3: which edges to bend on.

Chromosome
    One bit per *candidate edge* of the pair (the paper: the 12 edges e1..e12 of its
    box). A 1-bit means "the path bends on this edge".

Decoding (documented, fixed for a whole run)
    The selected edges are visited in the order of their position along a *guide
    curve* from L_i to L_j: each candidate edge gets the arc-length parameter of the
    point of the guide closest to it, and selected edges are sorted by it (ties by edge
    index). The guide is the straight segment L_i L_j (the paper's setting: the edges are
    ordered by their projection on the axis from L_i to L_j) or, when the first
    generation is seeded from the visibility graph, that graph path (so the seed decodes
    to exactly the graph's edge order).

Fitness
    ``D_fitness / D_RCA x 100 %``, with D_RCA the length of the path the Recursive
    Compensation Algorithm puts through the decoded edges (:func:`.rca.rca_ragged`, one
    call for the whole generation of every pair of a batch). A decoding whose path enters an obstacle is
    penalised: its distance counts ``(1 + number of colliding segments)`` times (a
    harsher factor measured worse on the paper's box: colliding chromosomes still carry
    useful edges, e.g. e6 alone).

Operators
    Roulette-wheel selection, one-point crossover (probability p_c at a uniform locus),
    bit mutation (probability p_m per bit) and elitism: the best chromosomes survive
    unchanged, which is the modification that makes the MGA converge in probability to
    the global optimum (the best-so-far can never be lost, and mutation reaches every
    chromosome with positive probability). Optional repair operators (``local_search``)
    improve the elite deterministically: swap an edge whose node sits clamped at a
    vertex for the other edges of that vertex, drop an edge, add an edge of an obstacle
    the path cuts.

Lockstep (how it is computed, not what)
    The pairs of one batch evolve together: their populations are one (K, P, W) boolean
    array (pair k's chromosomes in its first C_k columns), evaluated once per generation
    (cache keys per row, the uncached rows decoded by a compiled kernel and compensated
    in one RCA call), and bred by one compiled crossover-and-mutation kernel. Every pair
    keeps its own random generator and draws from it exactly what the per-pair operators
    drew (``rng.choice`` for the parents, then the crossover coins, the loci and the
    mutation draws), so a pair's run does not depend on the other pairs of its batch.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from ..base.config import Config
from ..base.termination import NEVER, Termination
from ..datastructures.keytable import KeyTable, grown
from ..world.world import World
from .rca import rca_ragged


def segment_segment_closest(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points between segments p0p1 and q0q1 (broadcast over leading axes).

    Returns ``(s, t, dist)`` with the closest points ``p0 + s (p1 - p0)`` and
    ``q0 + t (q1 - q0)``. Minimises the convex quadratic |P(s) - Q(t)|^2 over the unit
    square: solve the unconstrained 2x2 system, then clamp s, recompute t, clamp t,
    recompute s (exact for this problem, Ericson's method).
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    tiny = 1e-300
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-14 * np.maximum(a * e, tiny), (b * f - c * e) / np.maximum(denom, tiny), 0.0)
        s = np.clip(np.where(a > tiny, s, 0.0), 0.0, 1.0)
        t = np.where(e > tiny, (b * s + f) / np.maximum(e, tiny), 0.0)
        t_cl = np.clip(t, 0.0, 1.0)
        s = np.where(t != t_cl, np.clip(np.where(a > tiny, (b * t_cl - c) / np.maximum(a, tiny), 0.0), 0.0, 1.0),
                     s)
        t = t_cl
    cp = p0 + s[..., None] * d1
    cq = q0 + t[..., None] * d2
    return s, t, np.linalg.norm(cp - cq, axis=-1)


def guide_keys(guide: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray) -> np.ndarray:
    """Arc-length position along the polyline ``guide`` (k,3) of the point closest to each edge."""
    g0, g1 = guide[:-1], guide[1:]
    seg_len = np.linalg.norm(g1 - g0, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s, _, dist = segment_segment_closest(g0[None, :, :], g1[None, :, :],
                                         edge_a[:, None, :], edge_b[:, None, :])
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(edge_a))
    return cum[best] + s[rows, best] * seg_len[best]


@njit(cache=True, nogil=True)
def _decode_rows(pop, kk, rr, perm, C, pc, counts):
    """Decode rows ``pop[kk[i], rr[i]]`` of a (K, P, W) population: the candidate
    indices of their 1-bits in visiting order (``perm[k, :C[k]]``), one row after the
    other into ``pc``, their number per row into ``counts``. Returns the entries used."""
    n = 0
    for i in range(kk.shape[0]):
        k = kk[i]
        r = rr[i]
        n0 = n
        for j in range(C[k]):
            c = perm[k, j]
            if pop[k, r, c]:
                pc[n] = c
                n += 1
        counts[i] = n - n0
    return n


@njit(cache=True, nogil=True)
def _crossover(pop, par, xo, locus, flips, foff, C, pm, out):
    """One-point crossover and bit mutation of every pair's parents (K, n, 2) into
    ``out`` (K, P, W): children 2i and 2i + 1 of parents A, B take A's and B's bits
    before the locus and swap the tails from it on (when ``xo``); bit c of a child flips
    where its uniform draw ``flips[foff[k] + row * C[k] + c]`` is below ``pm``."""
    K, P, _ = out.shape
    for k in range(K):
        Ck = C[k]
        for i in range(par.shape[1]):
            a = par[k, i, 0]
            b = par[k, i, 1]
            lo = locus[k, i] if xo[k, i] else Ck
            for h in range(2):
                row = 2 * i + h
                if row >= P:
                    break
                first, second = (a, b) if h == 0 else (b, a)
                base = foff[k] + row * Ck
                for c in range(Ck):
                    bit = pop[k, second, c] if c >= lo else pop[k, first, c]
                    out[k, row, c] = bit != (flips[base + c] < pm)
    return out


@njit(cache=True, nogil=True)
def _path_segments(S, G, nodes, off):
    """The segments of every path (row r: ``S[r]`` -> its nodes ``nodes[off[r]:off[r + 1]]``
    -> ``G[r]``) one row after the other: their starts and ends ((N + B, 3) each; row r's
    ``off[r + 1] - off[r] + 1`` segments from ``off[r] + r`` on)."""
    B = off.shape[0] - 1
    M = nodes.shape[0] + B
    P0 = np.empty((M, 3))
    P1 = np.empty((M, 3))
    for r in range(B):
        k = off[r] + r
        for x in range(3):
            P0[k, x] = S[r, x]
        for i in range(off[r], off[r + 1]):
            for x in range(3):
                P1[k, x] = nodes[i, x]
                P0[k + 1, x] = nodes[i, x]
            k += 1
        for x in range(3):
            P1[k, x] = G[r, x]
    return P0, P1


@dataclass
class _Cached:
    """One chromosome's result: RCA length, colliding segments, edge parameters and the
    candidate indices in visiting order; ``id`` is its index in its problem's store."""

    length: float
    collisions: int
    t: np.ndarray
    order: np.ndarray
    id: int = -1


class ResultStore:
    """The results an evaluator has computed, by chromosome: a :class:`.KeyTable` from
    (problem, packed chromosome bits) to a result id, and per id the RCA length, the
    colliding segments, and where its edge parameters and visiting order lie in two flat
    buffers. A whole population is looked up and stored with one compiled call each; a
    result's :class:`_Cached` view is made only when asked for (:meth:`result`, always the
    same object for one id)."""

    def __init__(self) -> None:
        self.keys = KeyTable()
        self.length = np.empty(256)
        self.collisions = np.empty(256, dtype=np.int64)
        self.tlo = np.zeros(257, dtype=np.int64)
        self.tbuf = np.empty(4096)
        self.obuf = np.empty(4096, dtype=np.int64)
        self._memo: dict[int, _Cached] = {}

    @property
    def n(self) -> int:
        """How many results are stored (ids ``0..n-1``)."""
        return self.keys.n

    def lookup(self, keys: np.ndarray, nbytes: np.ndarray, uid: np.ndarray) -> np.ndarray:
        """Per row of ``keys`` (R, nb) uint8: its result id, or ``-1 - j`` when it is not
        stored (``j``: the first row of ``keys`` with the same chromosome)."""
        return self.keys.lookup(keys, nbytes, uid)

    def add(self, keys: np.ndarray, nbytes: np.ndarray, uid: np.ndarray, rows: np.ndarray,
            lengths: np.ndarray, collisions: np.ndarray, t: np.ndarray, order: np.ndarray,
            counts: np.ndarray) -> int:
        """Store the results of the (new, distinct) rows ``rows`` of ``keys``: row x's
        edge parameters and visiting order are the x-th run of ``counts[x]`` entries of
        ``t`` and ``order``. Returns the first new id (the rows get consecutive ids)."""
        n0 = self.keys.insert(keys, nbytes, uid, rows)
        n1 = self.keys.n
        self.length = grown(self.length, n1)
        self.collisions = grown(self.collisions, n1)
        self.length[n0:n1] = lengths
        self.collisions[n0:n1] = collisions
        self.tlo = grown(self.tlo, n1 + 1)
        e0 = int(self.tlo[n0])
        np.cumsum(counts, out=self.tlo[n0 + 1:n1 + 1])
        self.tlo[n0 + 1:n1 + 1] += e0
        e1 = int(self.tlo[n1])
        self.tbuf = grown(self.tbuf, e1)
        self.obuf = grown(self.obuf, e1)
        self.tbuf[e0:e1] = t
        self.obuf[e0:e1] = order
        return n0

    def result(self, i: int) -> _Cached:
        """The result with id ``i``."""
        c = self._memo.get(i)
        if c is None:
            lo, hi = int(self.tlo[i]), int(self.tlo[i + 1])
            c = self._memo[i] = _Cached(float(self.length[i]), int(self.collisions[i]), self.tbuf[lo:hi].copy(),
                                        self.obuf[lo:hi].copy(), i)
        return c


_UIDS = itertools.count()


class PairProblem:
    """One goal pair's chromosome space: candidate edges and decoding order (its results
    are kept by the evaluator's :class:`ResultStore`, under the problem's ``uid``)."""

    def __init__(self, world: World, p: np.ndarray, q: np.ndarray, cand_ids: np.ndarray,
                 keys: np.ndarray) -> None:
        self.world = world
        self.p = np.asarray(p, dtype=float)
        self.q = np.asarray(q, dtype=float)
        self.pq = np.concatenate([self.p, self.q])
        self.cand_ids = np.asarray(cand_ids, dtype=np.int64)
        self.keys = np.asarray(keys, dtype=float)
        self.uid = next(_UIDS)
        self.evaluations = 0

    @cached_property
    def a(self) -> np.ndarray:
        """(C, 3) first end of each candidate edge."""
        return np.asarray(self.world.edge_a, dtype=float)[self.cand_ids]

    @cached_property
    def b(self) -> np.ndarray:
        """(C, 3) second end of each candidate edge."""
        return np.asarray(self.world.edge_b, dtype=float)[self.cand_ids]

    @cached_property
    def perm(self) -> np.ndarray:
        """The candidate indices in visiting order (sort by key, ties by index)."""
        return np.lexsort((np.arange(len(self.keys)), self.keys))

    @cached_property
    def rank(self) -> np.ndarray:
        """Visiting rank of each candidate under the decoding (the inverse of ``perm``)."""
        rank = np.empty(len(self.cand_ids), dtype=np.int64)
        rank[self.perm] = np.arange(len(self.keys))
        return rank

    @property
    def n_candidates(self) -> int:
        """Chromosome length."""
        return len(self.cand_ids)

    def decode(self, bits: np.ndarray) -> np.ndarray:
        """Candidate indices of the 1-bits in visiting order."""
        sel = np.flatnonzero(bits)
        return sel[np.argsort(self.rank[sel], kind="stable")]

    def points(self, order: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The path L_i -> nodes -> L_j for a decoded chromosome and its RCA parameters."""
        nodes = self.a[order] + t[:, None] * (self.b[order] - self.a[order])
        return np.vstack([self.p[None], nodes, self.q[None]])


class Evaluation:
    """The MGA's view of a batch of chromosomes of one pair: their result ids in the
    evaluator's store, and the arrays the fitness and the ranking read."""

    def __init__(self, store: ResultStore, ids: np.ndarray) -> None:
        self.store = store
        self.ids = ids
        self.length = store.length[ids]           # (P,) RCA length (inf for a chromosome over ``max_edges``)
        self.collisions = store.collisions[ids]   # (P,) number of path segments entering an obstacle
        self.distance = penalised(self.length, self.collisions)   # (P,) what the fitness sees

    def result(self, k: int) -> _Cached:
        """Row ``k``'s result."""
        return self.store.result(int(self.ids[k]))

    @property
    def cached(self) -> list[_Cached]:
        """Every row's result."""
        return [self.store.result(i) for i in self.ids.tolist()]

    @property
    def t(self) -> list[np.ndarray]:
        """Per chromosome, the edge parameters in visiting order."""
        return [c.t for c in self.cached]

    @property
    def order(self) -> list[np.ndarray]:
        """Per chromosome, the candidate indices in visiting order."""
        return [c.order for c in self.cached]


class BatchEvaluator:
    """Evaluates chromosomes of many pairs at once: one RCA call, one collision call.

    Batching across pairs matters: RCA's cost is dominated by per-call work, so the
    populations of every pair of a plan are compensated together. The rows travel as flat
    ragged arrays (global edge ids, counts per row) from the decoding to the compiled RCA
    and collision kernels; a row's result does not depend on its batch.
    """

    def __init__(self, world: World, rca_tol: float, rca_max_iter: int = 2000, accelerate: bool = True,
                 max_edges: int | None = None) -> None:
        self.world = world
        self.rca_tol = rca_tol
        self.rca_max_iter = rca_max_iter
        self.accelerate = accelerate
        self.max_edges = max_edges
        self.evaluations = 0
        self.rca_time = 0.0
        self.check_time = 0.0
        self._ea = np.ascontiguousarray(np.asarray(world.edge_a, dtype=float).reshape(-1, 3))
        self._eb = np.ascontiguousarray(np.asarray(world.edge_b, dtype=float).reshape(-1, 3))
        self.store = ResultStore()

    def _evaluate_flat(self, S: np.ndarray, G: np.ndarray, gid: np.ndarray, counts: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RCA lengths, collision counts and edge parameters of ``B`` rows given flat: row
        ``r`` goes from ``S[r]`` over the global edges ``gid[c_r : c_r + counts[r]]`` (the
        rows one after the other) to ``G[r]``. The parameters come back in ``gid``'s layout
        (zeros for a row over ``max_edges``)."""
        B = len(counts)
        counts = np.asarray(counts, dtype=np.int64)
        too_many = counts > self.max_edges if self.max_edges is not None else None
        if too_many is not None and too_many.any():
            keep = ~np.repeat(too_many, counts)
            gid = gid[keep]
            n = np.where(too_many, 0, counts)
        else:
            too_many = None
            n = counts
        off = np.zeros(B + 1, dtype=np.int64)
        np.cumsum(n, out=off[1:])
        t0 = time.monotonic()
        res = rca_ragged(S, G, self._ea[gid], self._eb[gid], off, tol=self.rca_tol,
                         max_iterations=self.rca_max_iter, accelerate=self.accelerate)
        self.rca_time += time.monotonic() - t0
        self.evaluations += B
        # every segment of every path (start, its nodes, goal), in one batched collision call
        t0 = time.monotonic()
        P0, P1 = _path_segments(np.ascontiguousarray(S, dtype=float), np.ascontiguousarray(G, dtype=float),
                                res.nodes, off)
        blocked = self.world.segments_blocked(P0, P1) if len(P0) else np.zeros(0, bool)
        # row r's segments start at off[r] + r (every row has at least one)
        coll = np.add.reduceat(blocked.astype(np.int64), off[:-1] + np.arange(B)) if B else np.zeros(0, np.int64)
        self.check_time += time.monotonic() - t0
        lengths, t = res.lengths, res.t
        if too_many is not None:
            lengths = np.where(too_many, np.inf, lengths)
            coll = np.where(too_many, counts, coll)
            t = np.zeros(len(keep))
            t[keep] = res.t
        return lengths, coll, t

    def _flat_items(self, items: list[tuple[PairProblem, np.ndarray]]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(starts, goals, global edge ids, counts) of (problem, visiting order) items."""
        B = len(items)
        counts = np.fromiter((len(o) for _, o in items), dtype=np.int64, count=B)
        SG = np.stack([pr.pq for pr, _ in items]) if B else np.zeros((0, 6))
        gids = [pr.cand_ids[np.asarray(o, dtype=np.int64)] for pr, o in items]
        gid = np.concatenate(gids) if gids else np.zeros(0, np.int64)
        return SG[:, :3], SG[:, 3:], gid, counts

    def evaluate_orders(self, items: list[tuple[PairProblem, np.ndarray]]
                        ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """RCA lengths, collision counts and edge parameters of explicit visiting orders.

        ``items`` pairs a problem with a sequence of its candidate indices.
        """
        B = len(items)
        if B == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64), []
        S, G, gid, counts = self._flat_items(items)
        for pr, _ in items:
            pr.evaluations += 1
        lens, coll, t = self._evaluate_flat(S, G, gid, counts)
        bounds = np.r_[0, np.cumsum(counts)].tolist()
        return lens, coll, [t[bounds[r]:bounds[r + 1]] for r in range(B)]

    def evaluate(self, items: list[tuple[PairProblem, np.ndarray]]) -> list[_Cached]:
        """Evaluate (problem, chromosome) items; uncached ones in one batch."""
        if not items:
            return []
        packed = [np.packbits(np.asarray(bits, dtype=bool)) for _, bits in items]
        nbytes = np.fromiter((len(x) for x in packed), dtype=np.int64, count=len(items))
        keys = np.zeros((len(items), max(1, int(nbytes.max()))), dtype=np.uint8)
        for r, x in enumerate(packed):
            keys[r, :len(x)] = x
        uid = np.fromiter((pr.uid for pr, _ in items), dtype=np.int64, count=len(items))
        ids = self._stored(keys, nbytes, uid, lambda rows: [(items[r][0], items[r][0].decode(items[r][1]))
                                                            for r in rows.tolist()])
        return [self.store.result(i) for i in ids.tolist()]

    def _stored(self, keys: np.ndarray, nbytes: np.ndarray, uid: np.ndarray, decode) -> np.ndarray:
        """Result ids of the chromosomes ``keys`` (packed bits per row, problem ``uid``),
        the unstored ones decoded (``decode(rows)``: their (problem, visiting order)),
        evaluated in one batch and stored."""
        look = self.store.lookup(keys, nbytes, uid)
        rows = np.flatnonzero(look == -1 - np.arange(len(look)))      # first rows of new chromosomes
        if len(rows):
            items = decode(rows)
            S, G, gid, counts = self._flat_items(items)
            lens, coll, t = self._evaluate_flat(S, G, gid, counts)
            order = np.concatenate([o for _, o in items]).astype(np.int64) if len(gid) else np.zeros(0, np.int64)
            id0 = self.store.add(keys, nbytes, uid, rows, lens, coll, t, order, counts)
            for pr, _ in items:
                pr.evaluations += 1
            new_id = np.empty(len(look), dtype=np.int64)
            new_id[rows] = id0 + np.arange(len(rows))
            look = np.where(look >= 0, look, new_id[np.maximum(-1 - look, 0)])
        return look

    def evaluate_population(self, pr: PairProblem, chroms: np.ndarray) -> Evaluation:
        """Evaluate one pair's population (convenience over :meth:`evaluate_populations`)."""
        return self.evaluate_populations([(pr, chroms)])[0]

    def evaluate_populations(self, pops: list[tuple[PairProblem, np.ndarray]]) -> list[Evaluation]:
        """Evaluate the populations (P, C) of several pairs in one batch (populations of
        one size share one :meth:`evaluate_stack` call)."""
        out: list[Evaluation | None] = [None] * len(pops)
        by_size: dict[int, list[int]] = {}
        for k, (_, chroms) in enumerate(pops):
            by_size.setdefault(len(chroms), []).append(k)
        for ks in by_size.values():
            stack = PopulationStack([pops[k][0] for k in ks])
            pop = np.zeros((len(ks), len(pops[ks[0]][1]), stack.width), dtype=bool)
            for x, k in enumerate(ks):
                pr, chroms = pops[k]
                pop[x, :, :pr.n_candidates] = np.asarray(chroms, dtype=bool)
            ids = self.evaluate_stack(stack, pop)
            for x, k in enumerate(ks):
                out[k] = Evaluation(self.store, ids[x])
        return out

    def evaluate_stack(self, stack: PopulationStack, pop: np.ndarray) -> np.ndarray:
        """Result ids (K, P) of the chromosomes ``pop`` (K, P, W) of the stack's problems
        (problem k's in ``pop[k, :, :C_k]``, the rest False), the uncached ones in one batch.

        The rows are looked up in the store by their packed bits (one compiled call); the
        uncached ones are decoded at once by a compiled kernel: their candidates read in
        visiting order, so the 1-bits of each row are its decoded edge sequence."""
        K, P, _ = pop.shape
        keys = np.packbits(pop, axis=2).reshape(K * P, -1)
        nbytes = np.repeat(stack.nbytes, P)
        uid = np.repeat(stack.uid, P)
        look = self.store.lookup(keys, nbytes, uid)
        rows = np.flatnonzero(look == -1 - np.arange(len(look)))      # first rows of new chromosomes
        if len(rows):
            kk, rr = rows // P, rows % P
            pc = np.empty(int(stack.C[kk].sum()), dtype=np.int64)
            counts = np.empty(len(kk), dtype=np.int64)
            pc = pc[:_decode_rows(pop, kk, rr, stack.perm, stack.C, pc, counts)]
            ri = np.repeat(kk, counts)
            SG = stack.pq[kk]
            lens, coll, t = self._evaluate_flat(SG[:, :3], SG[:, 3:], stack.cand[ri, pc], counts)
            id0 = self.store.add(keys, nbytes, uid, rows, lens, coll, t, pc, counts)
            for k, c in zip(*np.unique(kk, return_counts=True)):
                stack.problems[k].evaluations += int(c)
            new_id = np.empty(len(look), dtype=np.int64)
            new_id[rows] = id0 + np.arange(len(rows))
            look = np.where(look >= 0, look, new_id[np.maximum(-1 - look, 0)])
        return look.reshape(K, P)


class PopulationStack:
    """The pairs of one lockstep MGA run, their chromosomes padded to one width ``W``:
    per problem its candidate count, visiting order and candidate edge ids padded (the
    padding columns are never set), its two points, and its key width in bytes."""

    def __init__(self, problems: list[PairProblem]) -> None:
        self.problems = problems
        K = len(problems)
        self.C = np.array([pr.n_candidates for pr in problems], dtype=np.int64)
        W = self.width = max(1, int(self.C.max()) if K else 1)
        self.perm = np.tile(np.arange(W, dtype=np.int64), (K, 1))
        self.cand = np.zeros((K, W), dtype=np.int64)
        for k, pr in enumerate(problems):
            self.perm[k, :pr.n_candidates] = pr.perm
            self.cand[k, :pr.n_candidates] = pr.cand_ids
        self.pq = np.stack([pr.pq for pr in problems]) if K else np.zeros((0, 6))
        self.nbytes = (self.C + 7) // 8
        self.uid = np.array([pr.uid for pr in problems], dtype=np.int64)


COLLISION_PENALTY = 1.0
"""Each colliding segment multiplies a chromosome's distance by (1 + this) more."""


def penalised(length: float | np.ndarray, collisions: int | np.ndarray) -> float | np.ndarray:
    """The distance the fitness sees: D_RCA (1 + COLLISION_PENALTY x colliding segments).

    Ranking (and the elite) always puts collision-free chromosomes first; the fitness
    keeps colliding ones selectable, since they often hold half of a good edge set.
    """
    return length * (1.0 + COLLISION_PENALTY * collisions)


class PathEvaluator(PairProblem):
    """A single pair's problem with its own evaluator (for one-off and exhaustive use)."""

    def __init__(self, world: World, p: np.ndarray, q: np.ndarray, cand_ids: np.ndarray,
                 keys: np.ndarray, rca_tol: float, rca_max_iter: int = 2000, accelerate: bool = True,
                 max_edges: int | None = None) -> None:
        super().__init__(world, p, q, cand_ids, keys)
        self.batch = BatchEvaluator(world, rca_tol, rca_max_iter, accelerate, max_edges)

    def evaluate(self, chroms: np.ndarray) -> Evaluation:
        """Evaluate a batch (P, C) of this pair's chromosomes."""
        return self.batch.evaluate_population(self, chroms)

    def evaluate_orders(self, orders: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Evaluate explicit visiting orders of this pair."""
        return self.batch.evaluate_orders([(self, np.asarray(o, dtype=np.int64)) for o in orders])


@dataclass(frozen=True)
class MGAConfig(Config):
    """The MGA's parameters (defaults: the paper's population 20, 10 generations,
    p_c 0.7, p_m 0.02; the rest are this implementation's, see the parameter table)."""

    SECTION = "mga"
    population: int = 20
    generations: int = 10
    crossover_probability: float = 0.7
    mutation_probability: float = 0.02
    seed: int = 0
    elitism: int = 1
    d_fitness: float = 0.0
    seed_from_vgraph: bool = True
    prune_ellipsoid: bool = True
    local_search: bool = True
    initial_density: float = 0.25


@dataclass
class MGAResult:
    """The outcome of one pair's MGA run."""

    bits: np.ndarray                 # best chromosome
    length: float                    # its RCA length (inf if no collision-free one was found)
    feasible: bool                   # the best chromosome's path is collision-free
    points: np.ndarray               # its path L_i -> nodes -> L_j
    edges: np.ndarray                # global edge ids in visiting order
    order: np.ndarray                # candidate indices in visiting order
    generations: int                 # generations run
    found_generation: int            # generation in which the final best was found
    evaluations: int                 # distinct RCA evaluations of this pair
    history: list[dict] = field(default_factory=list)   # per generation, for --trace-mga


def _fitness(distance: np.ndarray, d_fit: float | np.ndarray) -> np.ndarray:
    """``D_fitness / D x 100 %`` (0 where D is 0 or not finite); ``d_fit`` broadcasts
    against ``distance`` without its last axis."""
    num = 100.0 * np.asarray(d_fit, dtype=float)[..., None] * np.ones(distance.shape)
    f = np.divide(num, distance, out=np.zeros(distance.shape), where=distance > 0)
    f[~np.isfinite(f)] = 0.0
    return f


def _rank(collisions: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Per row of (K, P) results, the indices best first: collision-free before colliding,
    then by (penalised) distance, ties by index."""
    K, P = distance.shape
    o = np.lexsort((distance.ravel(), (collisions > 0).ravel(), np.repeat(np.arange(K), P)))
    return o.reshape(K, P) - (np.arange(K) * P)[:, None]


def _better(a: _Cached, b: _Cached) -> bool:
    """Is result ``a`` strictly better than ``b`` (collision-free first, then shorter)?"""
    fa, fb = a.collisions == 0, b.collisions == 0
    if fa != fb:
        return bool(fa)
    da, db = penalised(a.length, a.collisions), penalised(b.length, b.collisions)
    return bool(da < db * (1 - 1e-12))


class _PairState:
    """One pair inside :class:`ModifiedGA`: its problem, random generator, best so far."""

    def __init__(self, pr: PairProblem, rng: np.random.Generator, d_fitness: float,
                 trace: list | None, labels: list[str] | None) -> None:
        self.pr = pr
        self.rng = rng
        self.d_fitness = d_fitness
        self.trace = trace
        self.labels = labels
        self.best_bits: np.ndarray = np.zeros(pr.n_candidates, dtype=bool)
        self.best: _Cached | None = None
        self.found = 0
        self.local_opt: _Cached | None = None       # the best as last improved by local search

    def record(self, gen: int, pop: np.ndarray, length: np.ndarray, collisions: np.ndarray,
               distance: np.ndarray, parents: np.ndarray, loci: np.ndarray) -> None:
        """Append generation ``gen`` (this pair's rows) to the trace, if any."""
        if self.trace is None:
            return
        fit = _fitness(distance, self.d_fitness)
        C = self.pr.n_candidates
        rows = []
        for k in range(len(pop)):
            rows.append({
                "index": k + 1,
                "parents": (int(parents[k, 0]), int(parents[k, 1])),
                "locus": int(loci[k]),
                "bits": "".join("1" if b else "0" for b in pop[k, :C]),
                "distance": float(distance[k]) if collisions[k] == 0 else float("inf"),
                "rca_length": float(length[k]),
                "collisions": int(collisions[k]),
                "fitness": float(fit[k]),
            })
        self.trace.append({"generation": gen, "rows": rows, "candidate_edges": list(self.labels or [])})


class ModifiedGA:
    """The modified Genetic Algorithm, run in lockstep over the pairs of a plan.

    Every generation of every pair is evaluated in one :class:`BatchEvaluator` call;
    each pair keeps its own random generator, so its run does not depend on which other
    pairs share the batch.
    """

    def __init__(self, evaluator: BatchEvaluator, config: MGAConfig) -> None:
        self.evaluator = evaluator
        self.cfg = config

    # --- repair operators -------------------------------------------------------------
    def _neighbours(self, st: _PairState, cur: np.ndarray, base: _Cached) -> list[np.ndarray]:
        """Swap, drop and add neighbours of ``cur`` (see the module docstring)."""
        pr = st.pr
        world = pr.world
        cand_pos = _cand_positions(pr)
        ev_vids = np.asarray(world.edge_vertex_ids)
        tclamp = 1e-9
        neigh: list[np.ndarray] = []
        for c in base.order:                                   # drop each selected edge
            nb = cur.copy()
            nb[c] = False
            neigh.append(nb)
        for c, tc in zip(base.order, base.t):                  # swap at a clamped vertex
            if tc <= tclamp or tc >= 1 - tclamp:
                vid = ev_vids[pr.cand_ids[c], 0 if tc <= tclamp else 1]
                for g in world.vertex_edges[vid]:
                    j = cand_pos.get(int(g))
                    if j is None or j == c or cur[j]:
                        continue
                    nb = cur.copy()
                    nb[c] = False
                    nb[j] = True
                    neigh.append(nb)
                    nb2 = cur.copy()
                    nb2[j] = True
                    neigh.append(nb2)
        if base.collisions > 0 and np.isfinite(base.length):   # add edges of cut obstacles
            pts = pr.points(base.order, base.t)
            by = np.asarray(world.segments_blocked_by(pts[:-1], pts[1:]))
            owners = np.flatnonzero(by.any(axis=0))
            if len(owners):
                edge_owner = np.asarray(world.edge_owner)[pr.cand_ids]
                for j in np.flatnonzero(np.isin(edge_owner, owners) & ~cur):
                    nb = cur.copy()
                    nb[j] = True
                    neigh.append(nb)
        return neigh

    def improve(self, states: list[_PairState], max_rounds: int = 8) -> None:
        """Deterministic local search on every pair's best chromosome, batched across pairs.

        Each round evaluates every neighbour of every still-improving pair in one call
        and moves each pair to its best neighbour if that is better.
        """
        # a chromosome already improved to a local optimum needs no second search
        active = [st for st in states if st.best is not None and st.pr.n_candidates
                  and st.local_opt is not st.best]
        for st in active:
            st.local_opt = st.best
        for _ in range(max_rounds):
            if not active:
                break
            items: list[tuple[PairProblem, np.ndarray]] = []
            spans: list[tuple[_PairState, int, int]] = []
            for st in active:
                nb = self._neighbours(st, st.best_bits, st.best)
                spans.append((st, len(items), len(items) + len(nb)))
                items.extend((st.pr, x) for x in nb)
            res = self.evaluator.evaluate(items) if items else []
            nxt = []
            for st, a, b in spans:
                if a == b:
                    continue
                k = min(range(a, b), key=lambda r: (res[r].collisions > 0,
                                                     penalised(res[r].length, res[r].collisions)))
                if _better(res[k], st.best):
                    st.best_bits, st.best = items[k][1].copy(), res[k]
                    st.local_opt = st.best
                    nxt.append(st)
            active = nxt

    # --- the GA -----------------------------------------------------------------------
    def _initial(self, st: _PairState, seeds: list[np.ndarray]) -> np.ndarray:
        cfg, rng = self.cfg, st.rng
        C = st.pr.n_candidates
        P = max(2, cfg.population)
        if seeds:
            # around seeds a sparse random chromosome is more useful than a dense one
            density = min(cfg.initial_density, 3.0 / max(C, 1))
        else:
            density = cfg.initial_density
        pop = rng.random((P, C)) < density
        for k, s in enumerate(seeds[:P]):
            pop[k] = s
        if seeds:
            # half of the rest: mutants of the seeds (one to three flips at distinct loci,
            # drawn for all of them at once: the first loci of a random permutation per row)
            rows = np.array([k for k in range(len(seeds), P) if k % 2 == 1], dtype=np.int64)
            if len(rows):
                nflip = np.minimum(C, 1 + rows % 3)
                perm = np.argsort(rng.random((len(rows), C)), axis=1)
                flip = np.zeros((len(rows), C), dtype=bool)
                r_idx = np.repeat(np.arange(len(rows)), nflip)
                c_idx = perm[r_idx, np.concatenate([np.arange(f) for f in nflip])]
                flip[r_idx, c_idx] = True
                base = np.array([seeds[k % len(seeds)] for k in rows], dtype=bool)
                pop[rows] = base ^ flip
        return pop

    def _children(self, live: list[_PairState], stack: PopulationStack, pop: np.ndarray, distance: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next generation of every pair (K, P, W): roulette-wheel selection of parent
        pairs, one-point crossover and bit mutation; also the parents (K, P, 2), 1-based,
        and crossover loci (K, P) for traces.

        Each pair draws from its own generator, in a fixed order and exactly what
        ``rng.choice(P, size=(n, 2), p=prob)`` (parents), ``rng.random(n)`` (crossover?),
        ``rng.integers(1, C, size=n)`` (loci) and ``rng.random((2n, C))`` (mutations) draw;
        the operators then run on all pairs at once."""
        cfg = self.cfg
        K, P, W = pop.shape
        n = (P + 1) // 2
        fit = _fitness(distance, np.array([st.d_fitness for st in live]))
        total = fit.sum(axis=1)
        prob = np.divide(fit, total[:, None], out=np.full((K, P), 1.0 / P), where=(total > 0)[:, None])
        cdf = np.cumsum(prob, axis=1)
        cdf /= cdf[:, -1:]
        u = np.empty((K, n, 2))
        ux = np.empty((K, n))
        loc = np.zeros((K, n), dtype=np.int64)
        flips = []
        for k, st in enumerate(live):
            rng, C = st.rng, int(stack.C[k])
            u[k] = rng.random((n, 2))
            ux[k] = rng.random(n)
            if C > 1:
                loc[k] = rng.integers(1, C, size=n)
            flips.append(rng.random(2 * n * C))            # = rng.random((2n, C)), row-major
        # roulette wheel: the first index whose cumulative probability exceeds the draw
        # (searchsorted side="right", as rng.choice)
        par = (cdf[:, None, None, :] <= u[..., None]).sum(axis=-1)               # (K, n, 2)
        xo = (ux < cfg.crossover_probability) & (stack.C > 1)[:, None]
        locus = np.where(xo, loc, 0)
        foff = np.zeros(K, dtype=np.int64)
        np.cumsum((2 * n) * stack.C[:-1], out=foff[1:])
        children = _crossover(pop, par, xo, locus, np.concatenate(flips), foff, stack.C,
                              float(cfg.mutation_probability), np.zeros((K, P, W), dtype=bool))
        parents = np.repeat(par + 1, 2, axis=1)[:, :P]
        loci = np.repeat(locus, 2, axis=1)[:, :P]
        return children, parents, loci

    def run(self, problems: list[PairProblem], rngs: list[np.random.Generator],
            seeds: list[list[np.ndarray]] | None = None, traces: list[list | None] | None = None,
            labels: list[list[str] | None] | None = None, stop: Termination = NEVER) -> list[MGAResult]:
        """Run the MGA for every problem (in lockstep); returns one result per problem."""
        cfg = self.cfg
        n = len(problems)
        seeds = seeds or [[] for _ in range(n)]
        traces = traces or [None] * n
        labels = labels or [None] * n
        states = []
        for k, pr in enumerate(problems):
            straight = float(np.linalg.norm(pr.q - pr.p))
            d_fit = cfg.d_fitness if cfg.d_fitness > 0 else straight
            states.append(_PairState(pr, rngs[k], d_fit, traces[k], labels[k]))
        live = [st for st in states if st.pr.n_candidates > 0]
        gens_run = self._lockstep(live, [sd for st, sd in zip(states, seeds) if st.pr.n_candidates > 0],
                                  stop) if live else 0
        out = []
        for st in states:
            pr = st.pr
            if st.best is None:
                out.append(MGAResult(bits=np.zeros(pr.n_candidates, bool), length=float("inf"), feasible=False,
                                     points=np.vstack([pr.p, pr.q]), edges=np.zeros(0, np.int64),
                                     order=np.zeros(0, np.int64), generations=0, found_generation=0,
                                     evaluations=pr.evaluations, history=st.trace or []))
                continue
            b = st.best
            feasible = bool(b.collisions == 0 and np.isfinite(b.length))
            out.append(MGAResult(bits=st.best_bits, length=b.length if feasible else float("inf"),
                                 feasible=feasible, points=pr.points(b.order, b.t), edges=pr.cand_ids[b.order],
                                 order=b.order, generations=gens_run, found_generation=st.found,
                                 evaluations=pr.evaluations, history=st.trace if st.trace is not None else []))
        return out

    def _lockstep(self, live: list[_PairState], seeds: list[list[np.ndarray]], stop: Termination) -> int:
        """The generations of every pair of ``live`` together, their populations one
        (K, P, W) array; returns the number of generations run."""
        cfg = self.cfg
        stack = PopulationStack([st.pr for st in live])
        K, W = len(live), stack.width
        ar = np.arange(K)
        pop = np.zeros((K, max(2, cfg.population), W), dtype=bool)
        for k, (st, sd) in enumerate(zip(live, seeds)):
            pop[k, :, :st.pr.n_candidates] = self._initial(st, [np.asarray(s, dtype=bool) for s in sd])
        P = pop.shape[1]
        traced = [k for k, st in enumerate(live) if st.trace is not None]
        store = self.evaluator.store

        def evaluate(pop: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            ids = self.evaluator.evaluate_stack(stack, pop)
            length, coll = store.length[ids], store.collisions[ids]
            return ids, length, coll, penalised(length, coll)

        def sync(changed: np.ndarray) -> None:
            """The best-so-far arrays of the pairs ``changed`` from their states."""
            for k in changed.tolist():
                st = live[k]
                best_bits[k, :st.pr.n_candidates] = st.best_bits
                best_id[k] = st.best.id
                best_d[k] = penalised(st.best.length, st.best.collisions)
                best_free[k] = st.best.collisions == 0

        def record(g: int, parents: np.ndarray, loci: np.ndarray) -> None:
            for k in traced:
                live[k].record(g, pop[k], length[k], coll[k], dist[k], parents[k], loci[k])

        ids, length, coll, dist = evaluate(pop)
        ranked = _rank(coll, dist)
        best_bits = pop[ar, ranked[:, 0]].copy()
        best_id = ids[ar, ranked[:, 0]].copy()
        best_d = dist[ar, ranked[:, 0]].copy()
        best_free = coll[ar, ranked[:, 0]] == 0
        for k, st in enumerate(live):
            st.best_bits = best_bits[k, :st.pr.n_candidates].copy()
            st.best = store.result(int(best_id[k]))
        record(0, np.zeros((K, P, 2), dtype=np.int64), np.zeros((K, P), dtype=np.int64))
        if cfg.local_search:
            self.improve(live)
            sync(np.flatnonzero(np.array([st.best.id for st in live]) != best_id))
        gens_run = 0
        n_el = min(cfg.elitism, cfg.population)
        for g in range(1, cfg.generations + 1):
            if stop.should_stop():
                break
            gens_run = g
            p_pop, p_ids, p_rank = pop, ids, ranked          # the previous generation
            pop, parents, loci = self._children(live, stack, pop, dist)
            ids, length, coll, dist = evaluate(pop)
            before = best_id.copy()
            if n_el > 0:
                _keep_elite(n_el, pop, ids, parents, loci, _rank(coll, dist), best_bits, best_id,
                            p_pop, p_ids, p_rank)
                length, coll = store.length[ids], store.collisions[ids]
                dist = penalised(length, coll)
            ranked = _rank(coll, dist)
            r0 = ranked[:, 0]
            c_free = coll[ar, r0] == 0
            c_d = dist[ar, r0]
            # strictly better than the best so far: collision-free first, then shorter
            better = np.where(c_free != best_free, c_free, c_d < best_d * (1 - 1e-12))
            for k in np.flatnonzero(better).tolist():
                st = live[k]
                st.best_bits = pop[k, r0[k], :st.pr.n_candidates].copy()
                st.best = store.result(int(ids[k, r0[k]]))
            sync(np.flatnonzero(better))
            if cfg.local_search:
                self.improve(live)
                sync(np.flatnonzero(np.array([st.best.id for st in live]) != best_id))
            for k in np.flatnonzero(best_id != before).tolist():
                live[k].found = g
            record(g, parents, loci)
        return gens_run


def _keep_elite(n_el: int, pop: np.ndarray, ids: np.ndarray, parents: np.ndarray, loci: np.ndarray,
                ranked: np.ndarray, best_bits: np.ndarray, best_id: np.ndarray, p_pop: np.ndarray,
                p_ids: np.ndarray, p_rank: np.ndarray) -> None:
    """Elitism, in place: the best so far (and the next best ``n_el - 1`` of the previous
    generation) replace the worst children (``ranked``: the children ranked best first)
    unchanged; an elite is its own parent. Their results are known: the rows' result ids
    are replaced with them."""
    ar = np.arange(pop.shape[0])
    worst = ranked[:, ::-1][:, :n_el]
    for e in range(n_el):
        w = worst[:, e]
        if e == 0:
            pop[ar, w] = best_bits
            ids[ar, w] = best_id
        else:
            src = p_rank[:, e - 1]
            pop[ar, w] = p_pop[ar, src]
            ids[ar, w] = p_ids[ar, src]
        parents[ar, w] = (p_rank[:, e] + 1)[:, None]
        loci[ar, w] = 0


def _cand_positions(pr: PairProblem) -> dict[int, int]:
    d = getattr(pr, "_cand_pos", None)
    if d is None:
        d = {int(g): i for i, g in enumerate(pr.cand_ids)}
        pr._cand_pos = d
    return d
