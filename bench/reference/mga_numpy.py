"""The former MGA (one pair's population at a time, lists of small arrays), kept to test the
batched lockstep MGA of pathcoord_ros/core/mga.py against (test/test_pairwise.py: the same
legs bit for bit).

The modified Genetic Algorithm (MGA) of the paper's section 3: which edges to bend on.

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
    Compensation Algorithm puts through the decoded edges (:func:`.rca.rca_batch`, one
    call for the whole population). A decoding whose path enters an obstacle is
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
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pathcoord_ros.core.base.termination import NEVER, Termination
from pathcoord_ros.core.legs.mga import MGAConfig
from pathcoord_ros.core.legs.rca import rca_batch
from pathcoord_ros.core.world.world import World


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


@dataclass
class Evaluation:
    """The MGA's view of a batch of chromosomes of one pair."""

    length: np.ndarray       # (P,) RCA path length (inf for a chromosome over ``max_edges``, if set)
    collisions: np.ndarray   # (P,) number of path segments entering an obstacle
    distance: np.ndarray     # (P,) penalised distance used by the fitness
    t: list[np.ndarray]      # per chromosome, the edge parameters in visiting order
    order: list[np.ndarray]  # per chromosome, the candidate indices in visiting order


@dataclass
class _Cached:
    length: float
    collisions: int
    t: np.ndarray
    order: np.ndarray


class PairProblem:
    """One goal pair's chromosome space: candidate edges, decoding order, result cache."""

    def __init__(self, world: World, p: np.ndarray, q: np.ndarray, cand_ids: np.ndarray,
                 keys: np.ndarray) -> None:
        self.world = world
        self.p = np.asarray(p, dtype=float)
        self.q = np.asarray(q, dtype=float)
        self.cand_ids = np.asarray(cand_ids, dtype=np.int64)
        self.a = np.asarray(world.edge_a, dtype=float)[self.cand_ids]
        self.b = np.asarray(world.edge_b, dtype=float)[self.cand_ids]
        self.keys = np.asarray(keys, dtype=float)
        # Visiting rank of each candidate under the decoding (sort by key, ties by index).
        self.rank = np.empty(len(self.cand_ids), dtype=np.int64)
        self.rank[np.lexsort((np.arange(len(self.keys)), self.keys))] = np.arange(len(self.keys))
        self.cache: dict[bytes, _Cached] = {}
        self.evaluations = 0

    @property
    def n_candidates(self) -> int:
        """Chromosome length."""
        return len(self.cand_ids)

    @staticmethod
    def key(bits: np.ndarray) -> bytes:
        """Cache key of a chromosome."""
        return np.packbits(bits).tobytes() + len(bits).to_bytes(4, "little")

    def decode(self, bits: np.ndarray) -> np.ndarray:
        """Candidate indices of the 1-bits in visiting order."""
        sel = np.flatnonzero(bits)
        return sel[np.argsort(self.rank[sel], kind="stable")]

    def points(self, order: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The path L_i -> nodes -> L_j for a decoded chromosome and its RCA parameters."""
        nodes = self.a[order] + t[:, None] * (self.b[order] - self.a[order])
        return np.vstack([self.p[None], nodes, self.q[None]])


class BatchEvaluator:
    """Evaluates chromosomes of many pairs at once: one RCA call, one collision call.

    Batching across pairs matters: RCA's cost is dominated by per-call work, so the
    populations of every pair of a plan are compensated together.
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

    def evaluate_orders(self, items: list[tuple[PairProblem, np.ndarray]]
                        ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """RCA lengths, collision counts and edge parameters of explicit visiting orders.

        ``items`` pairs a problem with a sequence of its candidate indices.
        """
        B = len(items)
        if B == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64), []
        lens_o = np.array([len(o) for _, o in items])
        # no limit by default: RCA solves every row on its own, long rows cost only their length
        cap = int(lens_o.max()) if self.max_edges is None else int(self.max_edges)
        too_many = lens_o > cap
        L = max(1, int(min(lens_o.max(), cap)))
        ea = np.zeros((B, L, 3))
        eb = np.zeros((B, L, 3))
        mask = np.zeros((B, L), dtype=bool)
        st = np.empty((B, 3))
        gl = np.empty((B, 3))
        # gather every row's edges with one fancy index per problem
        by_pr: dict[int, tuple[PairProblem, list[int]]] = {}
        for r, (pr, _) in enumerate(items):
            by_pr.setdefault(id(pr), (pr, []))[1].append(r)
        for pr, rows_l in by_pr.values():
            rows = np.asarray(rows_l)
            st[rows] = pr.p
            gl[rows] = pr.q
            ok = rows[~too_many[rows]]
            if not len(ok):
                continue
            n_ok = lens_o[ok]
            r_idx = np.repeat(ok, n_ok)
            c_idx = np.concatenate([np.arange(k) for k in n_ok])
            o_idx = np.concatenate([items[r][1] for r in ok]).astype(np.int64)
            ea[r_idx, c_idx] = pr.a[o_idx]
            eb[r_idx, c_idx] = pr.b[o_idx]
            mask[r_idx, c_idx] = True
        t0 = time.monotonic()
        res = rca_batch(st, gl, ea, eb, mask, tol=self.rca_tol, max_iterations=self.rca_max_iter,
                        accelerate=self.accelerate)
        self.rca_time += time.monotonic() - t0
        self.evaluations += B
        # every segment of every path, in one batched collision call
        t0 = time.monotonic()
        nseg = np.where(too_many, 0, lens_o + 1)
        owner = np.repeat(np.arange(B), nseg)
        pos = np.concatenate([np.arange(k) for k in nseg]) if B else np.zeros(0, np.int64)
        chain = np.concatenate([st[:, None], res.nodes, gl[:, None]], axis=1)   # (B, L+2, 3)
        # padded nodes copy the previous valid point, so the goal must be placed explicitly
        chain[np.arange(B), np.minimum(lens_o, L) + 1] = gl
        P0 = chain[owner, pos]
        P1 = chain[owner, pos + 1]
        blocked = self.world.segments_blocked(P0, P1) if len(owner) else np.zeros(0, bool)
        coll = np.bincount(owner[blocked], minlength=B).astype(np.int64)
        self.check_time += time.monotonic() - t0
        lengths = np.where(too_many, np.inf, res.lengths)
        coll = np.where(too_many, lens_o, coll)
        ts = [np.zeros(len(o)) if too_many[r] else res.t[r, :len(o)].copy() for r, (_, o) in enumerate(items)]
        for pr, rows_l in by_pr.values():
            pr.evaluations += len(rows_l)
        return lengths, coll, ts

    def evaluate(self, items: list[tuple[PairProblem, np.ndarray]]) -> list[_Cached]:
        """Evaluate (problem, chromosome) items; uncached ones in one batch."""
        keys = [pr.key(bits) for pr, bits in items]
        todo: dict[tuple[int, bytes], tuple[PairProblem, np.ndarray]] = {}
        for (pr, bits), k in zip(items, keys):
            if k not in pr.cache and (id(pr), k) not in todo:
                todo[(id(pr), k)] = (pr, pr.decode(bits))
        if todo:
            lens, coll, ts = self.evaluate_orders(list(todo.values()))
            for r, ((_, k), (pr, o)) in enumerate(todo.items()):
                pr.cache[k] = _Cached(float(lens[r]), int(coll[r]), ts[r], o)
        return [pr.cache[k] for (pr, _), k in zip(items, keys)]

    def evaluate_population(self, pr: PairProblem, chroms: np.ndarray) -> Evaluation:
        """Evaluate one pair's population (convenience over :meth:`evaluate_populations`)."""
        return self.evaluate_populations([(pr, chroms)])[0]

    def evaluate_populations(self, pops: list[tuple[PairProblem, np.ndarray]]) -> list[Evaluation]:
        """Evaluate the populations (P, C) of several pairs in one batch.

        Cache keys and decodings are computed for a whole population at once: the
        columns are permuted into visiting order, so the 1-bits of each row, read left
        to right, are its decoded edge sequence.
        """
        todo: list[tuple[PairProblem, np.ndarray]] = []
        todo_keys: list[tuple[PairProblem, bytes]] = []
        all_keys: list[list[bytes]] = []
        for pr, chroms in pops:
            chroms = np.asarray(chroms, dtype=bool)
            packed = np.packbits(chroms, axis=1)
            suffix = chroms.shape[1].to_bytes(4, "little")
            keys = [row.tobytes() + suffix for row in packed]
            all_keys.append(keys)
            new_rows = []
            seen: set[bytes] = set()
            for r, k in enumerate(keys):
                if k not in pr.cache and k not in seen:
                    seen.add(k)
                    new_rows.append(r)
            if new_rows:
                perm = np.argsort(pr.rank, kind="stable")           # candidate index by visit rank
                sub = chroms[new_rows][:, perm]
                rr, cc = np.nonzero(sub)
                bounds = np.searchsorted(rr, np.arange(len(new_rows) + 1)).tolist()
                pc = perm[cc]
                for k, r in enumerate(new_rows):
                    todo.append((pr, pc[bounds[k]:bounds[k + 1]]))
                    todo_keys.append((pr, keys[r]))
        if todo:
            lens, coll, ts = self.evaluate_orders(todo)
            for r, ((pr, k), (_, o)) in enumerate(zip(todo_keys, todo)):
                pr.cache[k] = _Cached(float(lens[r]), int(coll[r]), ts[r], o)
        return [_as_evaluation([pr.cache[k] for k in keys]) for (pr, _), keys in zip(pops, all_keys)]


COLLISION_PENALTY = 1.0
"""Each colliding segment multiplies a chromosome's distance by (1 + this) more."""


def penalised(length: float | np.ndarray, collisions: int | np.ndarray) -> float | np.ndarray:
    """The distance the fitness sees: D_RCA (1 + COLLISION_PENALTY x colliding segments).

    Ranking (and the elite) always puts collision-free chromosomes first; the fitness
    keeps colliding ones selectable, since they often hold half of a good edge set.
    """
    return length * (1.0 + COLLISION_PENALTY * collisions)


def _as_evaluation(res: list[_Cached]) -> Evaluation:
    length = np.array([r.length for r in res])
    coll = np.array([r.collisions for r in res], dtype=np.int64)
    return Evaluation(length=length, collisions=coll, distance=penalised(length, coll),
                      t=[r.t for r in res], order=[r.order for r in res])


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


# The configuration is the product's (the same parameters, built from the table).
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


def _fitness(ev: Evaluation, d_fit: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        f = 100.0 * d_fit / ev.distance
    return np.where(np.isfinite(f), f, 0.0)


def _rank(ev: Evaluation) -> np.ndarray:
    """Indices best first: collision-free before colliding, then by (penalised) distance."""
    return np.lexsort((ev.distance, ev.collisions > 0))


def _better(a: _Cached, b: _Cached) -> bool:
    """Is result ``a`` strictly better than ``b`` (collision-free first, then shorter)?"""
    fa, fb = a.collisions == 0, b.collisions == 0
    if fa != fb:
        return bool(fa)
    da, db = penalised(a.length, a.collisions), penalised(b.length, b.collisions)
    return bool(da < db * (1 - 1e-12))


class _PairState:
    """The evolving state of one pair inside :class:`ModifiedGA`."""

    def __init__(self, pr: PairProblem, rng: np.random.Generator, d_fitness: float,
                 trace: list | None, labels: list[str] | None) -> None:
        self.pr = pr
        self.rng = rng
        self.d_fitness = d_fitness
        self.trace = trace
        self.labels = labels
        self.pop: np.ndarray = np.zeros((0, pr.n_candidates), dtype=bool)
        self.ev: Evaluation | None = None
        self.best_bits: np.ndarray = np.zeros(pr.n_candidates, dtype=bool)
        self.best: _Cached | None = None
        self.found = 0
        self.local_opt: _Cached | None = None       # the best as last improved by local search
        self.prev_pop: np.ndarray = self.pop
        self.prev_ev: Evaluation | None = None
        self.parents: np.ndarray = np.zeros((0, 2), dtype=np.int64)   # (P, 2) 1-based, for traces
        self.loci: np.ndarray = np.zeros(0, dtype=np.int64)

    def record(self, gen: int) -> None:
        if self.trace is None or self.ev is None:
            return
        fit = _fitness(self.ev, self.d_fitness)
        rows = []
        for k in range(len(self.pop)):
            rows.append({
                "index": k + 1,
                "parents": (int(self.parents[k, 0]), int(self.parents[k, 1])),
                "locus": int(self.loci[k]),
                "bits": "".join("1" if b else "0" for b in self.pop[k]),
                "distance": float(self.ev.distance[k]) if self.ev.collisions[k] == 0 else float("inf"),
                "rca_length": float(self.ev.length[k]),
                "collisions": int(self.ev.collisions[k]),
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

    def _children(self, st: _PairState) -> np.ndarray:
        cfg, rng = self.cfg, st.rng
        pop = st.pop
        P, C = pop.shape
        fit = _fitness(st.ev, st.d_fitness)
        total = fit.sum()
        prob = fit / total if total > 0 else np.full(P, 1.0 / P)
        n_pairs = (P + 1) // 2
        par = rng.choice(P, size=(n_pairs, 2), p=prob)
        do_x = rng.random(n_pairs) < cfg.crossover_probability
        loc = rng.integers(1, C, size=n_pairs) if C > 1 else np.zeros(n_pairs, dtype=np.int64)
        flips = rng.random((2 * n_pairs, C)) < cfg.mutation_probability
        # one-point crossover of every pair at once: the tails from the locus on swap
        locus = np.where(do_x & (C > 1), loc, 0) if C > 1 else np.zeros(n_pairs, dtype=np.int64)
        swap = (np.arange(C)[None, :] >= locus[:, None]) & (do_x & (C > 1))[:, None]
        A, B = pop[par[:, 0]], pop[par[:, 1]]
        children = np.empty((2 * n_pairs, C), dtype=bool)
        children[0::2] = np.where(swap, B, A) ^ flips[0::2]
        children[1::2] = np.where(swap, A, B) ^ flips[1::2]
        st.parents = np.repeat(par + 1, 2, axis=0)[:P]
        st.loci = np.repeat(locus, 2)[:P]
        return children[:P]

    def run(self, problems: list[PairProblem], rngs: list[np.random.Generator],
            seeds: list[list[np.ndarray]] | None = None, traces: list[list | None] | None = None,
            labels: list[list[str] | None] | None = None, stop: Termination = NEVER) -> list[MGAResult]:
        """Run the MGA for every problem (in lockstep); returns one result per problem."""
        cfg = self.cfg
        ev = self.evaluator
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
        # generation 0
        for st, sd in zip(states, seeds):
            if st.pr.n_candidates:
                st.pop = self._initial(st, [np.asarray(s, dtype=bool) for s in sd])
                st.parents = np.zeros((len(st.pop), 2), dtype=np.int64)
                st.loci = np.zeros(len(st.pop), dtype=np.int64)
        self._evaluate_all(live)
        for st in live:
            r0 = int(_rank(st.ev)[0])
            st.best_bits = st.pop[r0].copy()
            st.best = ev.evaluate([(st.pr, st.best_bits)])[0]
            st.record(0)
        if cfg.local_search:
            self.improve(live)
        gens_run = 0
        for g in range(1, cfg.generations + 1):
            if stop.should_stop():
                break
            gens_run = g
            for st in live:
                children = self._children(st)
                st.prev_pop, st.prev_ev = st.pop, st.ev
                st.pop = children
            self._evaluate_all(live)
            n_el = min(cfg.elitism, cfg.population)
            for st in live:
                if n_el > 0:
                    # elitism: the best so far (and the next best of the previous generation)
                    # replace the worst children unchanged; an elite is its own parent
                    worst = _rank(st.ev)[::-1][:n_el]
                    prev_rank = _rank(st.prev_ev)
                    elites = [st.best_bits] + [st.prev_pop[r] for r in prev_rank[:n_el - 1]]
                    for w, e, r in zip(worst, elites, prev_rank):
                        st.pop[w] = e
                        st.parents[w] = int(r) + 1
                        st.loci[w] = 0
            self._evaluate_all(live)                  # elites are cached: no new RCA work
            before = {id(st): st.best for st in live}
            for st in live:
                r0 = int(_rank(st.ev)[0])
                cand = ev.evaluate([(st.pr, st.pop[r0])])[0]
                if _better(cand, st.best):
                    st.best_bits, st.best = st.pop[r0].copy(), cand
            if cfg.local_search:
                self.improve(live)
            for st in live:
                if st.best is not before[id(st)]:
                    st.found = g
                st.record(g)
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

    def _evaluate_all(self, states: list[_PairState]) -> None:
        evs = self.evaluator.evaluate_populations([(st.pr, st.pop) for st in states])
        for st, e in zip(states, evs):
            st.ev = e


def _cand_positions(pr: PairProblem) -> dict[int, int]:
    d = getattr(pr, "_cand_pos", None)
    if d is None:
        d = {int(g): i for i, g in enumerate(pr.cand_ids)}
        pr._cand_pos = d
    return d
