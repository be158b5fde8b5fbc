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
    Compensation Algorithm puts through the decoded edges (:func:`.rca.rca_batch`, one
    call for the whole population). A decoding whose path enters an obstacle is
    penalised: its distance counts ``(1 + number of colliding segments)`` times.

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

from .rca import rca_batch
from .world import World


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
    """The MGA's view of a batch of chromosomes."""

    length: np.ndarray       # (P,) RCA path length (inf for a chromosome with too many edges)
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


class PathEvaluator:
    """Decodes chromosomes of one goal pair and evaluates them with batched RCA.

    Results are cached per chromosome (the MGA revisits many), and the number of
    distinct RCA evaluations is counted.
    """

    def __init__(self, world: World, p: np.ndarray, q: np.ndarray, cand_ids: np.ndarray,
                 keys: np.ndarray, rca_tol: float, rca_max_iter: int = 2000, accelerate: bool = True,
                 max_edges: int = 24) -> None:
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
        self.rca_tol = rca_tol
        self.rca_max_iter = rca_max_iter
        self.accelerate = accelerate
        self.max_edges = max_edges
        self.cache: dict[bytes, _Cached] = {}
        self.evaluations = 0
        self.rca_time = 0.0
        self.check_time = 0.0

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

    def evaluate(self, chroms: np.ndarray) -> Evaluation:
        """Evaluate a batch of chromosomes (P, C) bool: one RCA call, one collision call."""
        chroms = np.asarray(chroms, dtype=bool)
        P = len(chroms)
        todo: dict[bytes, np.ndarray] = {}
        keys = [np.packbits(c).tobytes() + len(c).to_bytes(4, "little") for c in chroms]
        for key, c in zip(keys, chroms):
            if key not in self.cache and key not in todo:
                todo[key] = c
        if todo:
            self._evaluate_new(todo)
        res = [self.cache[k] for k in keys]
        length = np.array([r.length for r in res])
        coll = np.array([r.collisions for r in res], dtype=np.int64)
        return Evaluation(length=length, collisions=coll, distance=length * (1.0 + coll),
                          t=[r.t for r in res], order=[r.order for r in res])

    def _evaluate_new(self, todo: dict[bytes, np.ndarray]) -> None:
        orders = [self.decode(c) for c in todo.values()]
        lengths, coll, ts = self.evaluate_orders(orders)
        for r, key in enumerate(todo):
            self.cache[key] = _Cached(float(lengths[r]), int(coll[r]), ts[r], orders[r])

    def evaluate_orders(self, orders: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """RCA lengths, collision counts and edge parameters of explicit visiting orders.

        ``orders`` are sequences of candidate indices (not chromosomes): one batched RCA
        call and one batched collision call for all of them.
        """
        B = len(orders)
        L = min(max([len(o) for o in orders] + [0]), self.max_edges)
        ea = np.zeros((B, max(L, 1), 3))
        eb = np.zeros((B, max(L, 1), 3))
        mask = np.zeros((B, max(L, 1)), dtype=bool)
        too_many = np.array([len(o) > self.max_edges for o in orders], dtype=bool)
        for r, o in enumerate(orders):
            if too_many[r]:
                continue
            ea[r, :len(o)] = self.a[o]
            eb[r, :len(o)] = self.b[o]
            mask[r, :len(o)] = True
        t0 = time.monotonic()
        res = rca_batch(self.p, self.q, ea, eb, mask, tol=self.rca_tol, max_iterations=self.rca_max_iter,
                        accelerate=self.accelerate)
        self.rca_time += time.monotonic() - t0
        self.evaluations += B
        # Collision check of every segment of every path, in one batched call.
        t0 = time.monotonic()
        starts, ends, owner = [], [], []
        for r, o in enumerate(orders):
            if too_many[r]:
                continue
            pts = np.vstack([self.p[None], res.nodes[r, :len(o)], self.q[None]])
            starts.append(pts[:-1])
            ends.append(pts[1:])
            owner.append(np.full(len(pts) - 1, r))
        coll = np.zeros(B, dtype=np.int64)
        if starts:
            blocked = self.world.segments_blocked(np.vstack(starts), np.vstack(ends))
            coll = np.bincount(np.concatenate(owner)[blocked], minlength=B).astype(np.int64)
        self.check_time += time.monotonic() - t0
        lengths = np.where(too_many, np.inf, res.lengths)
        coll = np.where(too_many, np.array([len(o) for o in orders]), coll)
        ts = [np.zeros(len(o)) if too_many[r] else res.t[r, :len(o)].copy() for r, o in enumerate(orders)]
        return lengths, coll, ts


@dataclass
class MGAConfig:
    """The MGA's parameters (defaults: the paper's)."""

    population: int = 20
    generations: int = 10
    crossover_probability: float = 0.7
    mutation_probability: float = 0.02
    elitism: int = 1
    d_fitness: float = 0.0
    local_search: bool = True
    initial_density: float = 0.15


@dataclass
class MGAResult:
    """The outcome of one MGA run."""

    bits: np.ndarray                 # best chromosome
    length: float                    # its RCA length (inf if no collision-free one was found)
    feasible: bool                   # the best chromosome's path is collision-free
    points: np.ndarray               # its path L_i -> nodes -> L_j
    edges: np.ndarray                # global edge ids in visiting order
    generations: int                 # generations run
    found_generation: int            # first generation whose population held the final best
    evaluations: int                 # distinct RCA evaluations
    history: list[dict] = field(default_factory=list)   # per generation, for --trace-mga


def _fitness(ev: Evaluation, d_fit: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        f = 100.0 * d_fit / ev.distance
    return np.where(np.isfinite(f), f, 0.0)


def _rank(ev: Evaluation) -> np.ndarray:
    """Indices best first: collision-free before colliding, then by (penalised) distance."""
    return np.lexsort((ev.distance, ev.collisions > 0))


class ModifiedGA:
    """The modified Genetic Algorithm over one pair's candidate edges."""

    def __init__(self, evaluator: PathEvaluator, config: MGAConfig, rng: np.random.Generator,
                 labels: list[str] | None = None) -> None:
        self.ev = evaluator
        self.cfg = config
        self.rng = rng
        self.labels = labels
        straight = float(np.linalg.norm(evaluator.q - evaluator.p))
        self.d_fitness = config.d_fitness if config.d_fitness > 0 else straight

    # --- repair operators -------------------------------------------------------------
    def improve(self, bits: np.ndarray, max_rounds: int = 8) -> np.ndarray:
        """Deterministic local search around ``bits``: swap, drop and add edges.

        Each round builds every neighbour in one batch, keeps the best if it is better
        (collision-free first, then shorter), and stops when nothing improves.
        """
        ev = self.ev
        world = ev.world
        C = ev.n_candidates
        cand_pos = {int(g): i for i, g in enumerate(ev.cand_ids)}
        vertex_edges = world.vertex_edges
        ev_vids = np.asarray(world.edge_vertex_ids)
        tclamp = 1e-9
        cur = bits.copy()
        for _ in range(max_rounds):
            base = ev.evaluate(cur[None])
            order, t = base.order[0], base.t[0]
            neigh: list[np.ndarray] = []
            # drop each selected edge
            for c in order:
                nb = cur.copy()
                nb[c] = False
                neigh.append(nb)
            # swap an edge clamped at one of its vertices for the other edges of that vertex
            for c, tc in zip(order, t):
                if tc <= tclamp or tc >= 1 - tclamp:
                    vid = ev_vids[ev.cand_ids[c], 0 if tc <= tclamp else 1]
                    for g in vertex_edges[vid]:
                        j = cand_pos.get(int(g))
                        if j is None or j == c:
                            continue
                        nb = cur.copy()
                        nb[c] = False
                        nb[j] = True
                        neigh.append(nb)
                        nb2 = cur.copy()
                        nb2[j] = True
                        neigh.append(nb2)
            # add an edge of every obstacle that a segment of the path cuts
            if base.collisions[0] > 0:
                pts = ev.points(order, t)
                owners = self._cut_obstacles(pts)
                if len(owners):
                    edge_owner = np.asarray(world.edge_owner)[ev.cand_ids]
                    for j in np.flatnonzero(np.isin(edge_owner, owners) & ~cur):
                        nb = cur.copy()
                        nb[j] = True
                        neigh.append(nb)
            if not neigh:
                break
            nbs = np.array(neigh, dtype=bool).reshape(-1, C)
            nev = ev.evaluate(nbs)
            best = int(_rank(nev)[0])
            cur_better = (nev.collisions[best] == 0) > (base.collisions[0] == 0) or (
                (nev.collisions[best] == 0) == (base.collisions[0] == 0)
                and nev.distance[best] < base.distance[0] * (1 - 1e-12))
            if not cur_better:
                break
            cur = nbs[best].copy()
        return cur

    def _cut_obstacles(self, pts: np.ndarray) -> np.ndarray:
        """Indices of the obstacles that the polyline ``pts`` enters."""
        world = self.ev.world
        by = world.segments_blocked_by(pts[:-1], pts[1:])
        by = np.asarray(by)
        if by.ndim == 2:
            return np.flatnonzero(by.any(axis=0))
        return np.unique(by[by >= 0])

    # --- the GA -----------------------------------------------------------------------
    def _record(self, gen: int, pop: np.ndarray, ev: Evaluation, parents: list[tuple[int, int]],
                loci: list[int], fit: np.ndarray) -> dict:
        rows = []
        for k in range(len(pop)):
            rows.append({
                "index": k + 1,
                "parents": parents[k],
                "locus": loci[k],
                "bits": "".join("1" if b else "0" for b in pop[k]),
                "distance": float(ev.distance[k]) if ev.collisions[k] == 0 else float("inf"),
                "rca_length": float(ev.length[k]),
                "collisions": int(ev.collisions[k]),
                "fitness": float(fit[k]),
            })
        return {"generation": gen, "rows": rows, "candidate_edges": list(self.labels or [])}

    def run(self, seeds: list[np.ndarray] | None = None, trace: list | None = None,
            deadline: float | None = None) -> MGAResult:
        """Run the MGA; ``seeds`` are chromosomes put into the first generation."""
        cfg, rng, ev = self.cfg, self.rng, self.ev
        C = ev.n_candidates
        P = max(2, cfg.population)
        pop = rng.random((P, C)) < cfg.initial_density
        seeds = [np.asarray(s, dtype=bool) for s in (seeds or [])]
        for k, s in enumerate(seeds[:P]):
            pop[k] = s
        # the rest of a seeded generation: mutants of the first seed (one or two flips)
        if seeds:
            for k in range(len(seeds), P):
                if k % 2 == 0:
                    continue                      # keep half random for diversity
                m = seeds[0].copy()
                for j in rng.choice(C, size=min(C, 1 + k % 3), replace=False):
                    m[j] = ~m[j]
                pop[k] = m
        parents = [(0, 0)] * P
        loci = [0] * P
        ev_pop = ev.evaluate(pop)
        best_bits = pop[_rank(ev_pop)[0]].copy()
        if cfg.local_search:
            best_bits = self.improve(best_bits)
        best_ev = ev.evaluate(best_bits[None])
        found = 0
        fit = _fitness(ev_pop, self.d_fitness)
        if trace is not None:
            trace.append(self._record(0, pop, ev_pop, parents, loci, fit))
        gens_run = 0
        for g in range(1, cfg.generations + 1):
            if deadline is not None and time.monotonic() > deadline:
                break
            gens_run = g
            total = fit.sum()
            prob = fit / total if total > 0 else np.full(P, 1.0 / P)
            children = np.empty_like(pop)
            parents = []
            loci = []
            k = 0
            while k < P:
                i, j = rng.choice(P, size=2, p=prob)
                a, b = pop[i].copy(), pop[j].copy()
                locus = 0
                if C > 1 and rng.random() < cfg.crossover_probability:
                    locus = int(rng.integers(1, C))
                    a[locus:], b[locus:] = pop[j][locus:], pop[i][locus:]
                for child in (a, b):
                    if k >= P:
                        break
                    flip = rng.random(C) < cfg.mutation_probability
                    children[k] = child ^ flip
                    parents.append((int(i) + 1, int(j) + 1))
                    loci.append(locus)
                    k += 1
            # elitism: the best so far replaces the worst children, unchanged
            n_el = min(cfg.elitism, P)
            ev_ch = ev.evaluate(children)
            if n_el > 0:
                worst = _rank(ev_ch)[::-1][:n_el]
                elites = [best_bits] + [pop[r] for r in _rank(ev_pop)[:n_el - 1]]
                for w, e in zip(worst, elites):
                    children[w] = e
                    parents[w] = (0, 0)
                    loci[w] = 0
                ev_ch = ev.evaluate(children)
            pop, ev_pop = children, ev_ch
            fit = _fitness(ev_pop, self.d_fitness)
            cand = pop[_rank(ev_pop)[0]].copy()
            if cfg.local_search:
                cand = self.improve(cand)
            cev = ev.evaluate(cand[None])
            if _better_pair(cev, best_ev):
                best_bits, best_ev = cand, cev
                found = g
            if trace is not None:
                trace.append(self._record(g, pop, ev_pop, parents, loci, fit))
        order, t = best_ev.order[0], best_ev.t[0]
        feasible = bool(best_ev.collisions[0] == 0 and np.isfinite(best_ev.length[0]))
        return MGAResult(bits=best_bits, length=float(best_ev.length[0]) if feasible else float("inf"),
                         feasible=feasible, points=ev.points(order, t), edges=ev.cand_ids[order],
                         generations=gens_run, found_generation=found, evaluations=ev.evaluations,
                         history=trace if trace is not None else [])


def _better_pair(a: Evaluation, b: Evaluation) -> bool:
    """Is the single evaluation ``a`` strictly better than ``b``?"""
    fa, fb = a.collisions[0] == 0, b.collisions[0] == 0
    if fa != fb:
        return bool(fa)
    return bool(a.distance[0] < b.distance[0] * (1 - 1e-12))
