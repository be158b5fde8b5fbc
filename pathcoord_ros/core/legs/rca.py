"""Recursive Compensation Algorithm (RCA): the shortest path through an ordered edge sequence.

Given a start ``L1``, a goal ``L2`` and an ordered sequence of edges (3D line segments
``a_i -> b_i``), find the nodes ``N_i = a_i + t_i (b_i - a_i)``, ``t_i in [0, 1]``, that
minimise the length of the polyline ``L1 -> N_1 -> ... -> N_n -> L2``. This is the cost
the modified Genetic Algorithm asks for each chromosome (an edge selection), so one call
evaluates a whole population (a *batch* of edge sequences). The solver is compiled (numba,
``cache=True``, no fastmath, the GIL released): each row is solved on its own, from its
own slice of flat arrays (ragged rows, no padding) and with its own exit, the tridiagonal
Newton systems by the Thomas algorithm; a row's result does not depend on its batch.

The paper's compensation (section 2, eqs. 14-20) moves one node at a time to the point
where the path through its two neighbours becomes straight once unfolded about the edge's
line. With ``u`` the unit edge direction, ``s_p = (p - a).u`` the coordinate of a point
``p`` along the edge (the paper's phi) and ``r_p = |p - a - s_p u|`` its distance from the
line (the paper's omega differences), the minimiser of ``|N_{i-1} N| + |N N_{i+1}|`` over
the line is

    s* = (1 - gamma_i) s_{i-1} + gamma_i s_{i+1},   gamma_i = r_{i-1} / (r_{i-1} + r_{i+1})

(eqs. 15-16), clamped to ``[0, |b - a|]``; the clamp is the exact constrained minimiser
because the one-dimensional function is convex. Nodes are swept ``i = 1..n`` in order, each
using the already-updated left neighbour ``N_{i-1}(k)`` and the old right neighbour
``N_{i+1}(k-1)`` (Gauss-Seidel, exactly as eqs. 16-20). For edges that are all parallel
(the paper's projection subspace) the gammas are constants and one sweep is the linear map
``Psi(k+1) = Gamma Psi(k) + Lambda U`` of eq. 22; :func:`rca_matrix` builds ``Gamma`` and
``Lambda`` (eqs. 23-24), whose spectral radius is below one (Theorem 2.1).

The total length ``f(t) = sum_k |N_{k+1} - N_k|`` is convex in ``t`` (a sum of norms of
affine functions), so its minimiser over the box ``[0, 1]^n`` is global (Theorem 2.3 in
this setting). ``accelerate=True`` reaches that same minimiser faster: after a few RCA
sweeps it takes safeguarded projected Newton steps on ``f`` (tridiagonal Hessian, active
set at the bounds, a step is kept only if the length does not increase, otherwise an RCA
sweep is taken instead).

One caveat of node-by-node compensation, which the paper does not discuss: ``f`` is not
differentiable where two consecutive free nodes coincide (two edges that share a vertex or
cross, with both nodes at that point). There a single node cannot move without lengthening
the path although the two moving together could shorten it, so plain RCA can stall at a
non-optimal point (see ``test_shared_vertex_kink``). The accelerated solver detects rows at
or heading for such a kink and re-solves them by Newton steps on the smoothed length
``sum sqrt(|N_{k+1} - N_k|^2 + mu^2)`` with ``mu -> 0`` (continuation), then finishes on the
true length with the kink nodes snapped onto the shared vertex when that does not lengthen
the path, and RCA sweeps to confirm; it never returns a longer path than its first RCA
sweeps gave. Plain RCA (``accelerate=False``) is the paper's algorithm, left as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..base.config import Config
from ..base.errors import InputError

__all__ = ["RCAResult", "path_length", "rca", "rca_batch", "rca_matrix", "rca_ragged", "rca_sweep"]

_EPS = float(np.finfo(float).eps)

# Accelerated solver constants (dimensionless; lengths are relative to the row's size,
# |L1 L2| + sum of edge lengths).
_PRE_SWEEPS = 2          # RCA sweeps before the first Newton step
_LINE_SEARCH = 30        # backtracking halvings tried on a smoothed level
_ARMIJO = 1e-4           # sufficient-decrease constant of the line search
_KINK = 1e-8             # a segment between two free nodes shorter than this is a kink
_KINK_NEAR = 1e-4        # ... and one shorter than this starts the smoothing continuation
_MU0 = 1e-3              # first smoothing radius of the kink continuation
_MU_FACTOR = 10.0        # smoothing radius reduction per continuation level
_MU_MIN = 1e-12          # below this the continuation hands over to the true length
_ACTIVE = 1e-12          # a node this close to an edge end (relative to the edge) may be held there


@dataclass(frozen=True)
class RCAConfig(Config):
    """The RCA's parameters: its tolerance (relative to the scene's size), its sweep limit
    and whether safeguarded Newton steps accelerate it."""

    SECTION = "rca"
    tolerance: float = 1e-12
    max_iterations: int = 2000
    accelerate: bool = True


@dataclass
class RCAResult:
    """Result of :func:`rca_batch` for ``B`` edge sequences padded to ``L`` edges (the
    padding is only the interface's: the solver never sees it).

    ``iterations`` counts compensation sweeps plus (when accelerated) Newton iterations;
    ``sweeps`` and ``newton_steps`` split it (accepted Newton steps only).
    """

    t: np.ndarray           # (B, L) edge parameters in [0, 1]; padded entries 0
    nodes: np.ndarray       # (B, L, 3) node positions (padded entries copy the previous valid point)
    lengths: np.ndarray     # (B,) total length L1 -> nodes -> L2
    iterations: np.ndarray  # (B,) number of compensation sweeps (+ Newton iterations) used
    last_step: np.ndarray   # (B,) largest node move in the last sweep / step [m]
    converged: np.ndarray   # (B,) bool
    sweeps: np.ndarray | None = None        # (B,) RCA sweeps among ``iterations``
    newton_steps: np.ndarray | None = None  # (B,) accepted Newton steps


# ----------------------------------------------------------------------------- matrices


def rca_matrix(gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The RCA matrix ``Gamma`` (n, n) and input matrix ``Lambda`` (n, 2) of eqs. 22-24.

    One Gauss-Seidel sweep of eq. 16 over parallel edges, with constant ``gamma_1..gamma_n``,
    is ``Psi(k+1) = Gamma Psi(k) + Lambda U``, ``U = [mu_1, mu_2]`` (the start's and goal's
    coordinates along the edges). Unrolling eq. 19 gives eq. 21:
    ``Gamma[i, c] = gamma_{c-1} prod_{m=c}^{i} (1 - gamma_m)`` for ``2 <= c <= i + 1``
    (first column zero), ``Lambda[i, 0] = prod_{j<=i} (1 - gamma_j)`` and
    ``Lambda[n, 1] = gamma_n`` (1-based indices as in the paper).
    """
    g = np.asarray(gamma, dtype=float).reshape(-1)
    n = g.size
    Gam = np.zeros((n, n))
    Lam = np.zeros((n, 2))
    if n == 0:
        return Gam, Lam
    om = 1.0 - g
    for i in range(n):                       # row i (0-based) = node i + 1
        Lam[i, 0] = np.prod(om[: i + 1])
        for c in range(1, min(i + 2, n)):    # column c (0-based) = phi_{c+1}(k-1), fed by gamma_c
            Gam[i, c] = g[c - 1] * np.prod(om[c: i + 1])
    Lam[n - 1, 1] = g[n - 1]
    return Gam, Lam


# ----------------------------------------------------------------------------- set-up


def _as_points(x: np.ndarray, name: str, B: int) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (B, 3))
    if arr.shape != (B, 3):
        raise InputError(f"rca: {name} must have shape (3,) or ({B}, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"rca: {name} has non-finite coordinates")
    return np.ascontiguousarray(arr, dtype=float)


def _flatten(start, goal, edge_a, edge_b, mask):
    """Padded batch -> ragged rows: (S, G, EA, EB, offsets, valid mask (B, L))."""
    ea = np.asarray(edge_a, dtype=float)
    eb = np.asarray(edge_b, dtype=float)
    if ea.ndim != 3 or ea.shape[2] != 3:
        raise InputError(f"rca: edge_a must have shape (B, L, 3), got {ea.shape}")
    if eb.shape != ea.shape:
        raise InputError(f"rca: edge_b has shape {eb.shape}, edge_a has {ea.shape}")
    B, L, _ = ea.shape
    S = _as_points(start, "start", B)
    G = _as_points(goal, "goal", B)
    if mask is None:
        valid = np.ones((B, L), dtype=bool)
    else:
        valid = np.asarray(mask)
        if valid.shape != (B, L):
            raise InputError(f"rca: mask must have shape ({B}, {L}), got {valid.shape}")
        valid = valid.astype(bool)
        if L > 1 and np.any(valid[:, 1:] & ~valid[:, :-1]):
            bad = int(np.flatnonzero(np.any(valid[:, 1:] & ~valid[:, :-1], axis=1))[0])
            raise InputError(f"rca: mask row {bad} is not a prefix (valid edges must come first)")
    EA = np.ascontiguousarray(ea[valid])
    EB = np.ascontiguousarray(eb[valid])
    if not (np.all(np.isfinite(EA)) and np.all(np.isfinite(EB))):
        raise InputError("rca: an edge has non-finite coordinates")
    off = np.zeros(B + 1, dtype=np.int64)
    np.cumsum(valid.sum(axis=1), out=off[1:])
    return S, G, EA, EB, off, valid


def _check_ragged(start, goal, edge_a, edge_b, offsets):
    off = np.asarray(offsets, dtype=np.int64).reshape(-1)
    if off.size < 1 or off[0] != 0 or np.any(np.diff(off) < 0):
        raise InputError("rca: offsets must start at 0 and be non-decreasing")
    B = off.size - 1
    EA = np.ascontiguousarray(np.asarray(edge_a, dtype=float).reshape(-1, 3))
    EB = np.ascontiguousarray(np.asarray(edge_b, dtype=float).reshape(-1, 3))
    if EA.shape != EB.shape or EA.shape[0] != off[-1]:
        raise InputError(f"rca: edge_a {EA.shape} / edge_b {EB.shape} do not match offsets[-1] = {off[-1]}")
    if not (np.all(np.isfinite(EA)) and np.all(np.isfinite(EB))):
        raise InputError("rca: an edge has non-finite coordinates")
    return _as_points(start, "start", B), _as_points(goal, "goal", B), EA, EB, off


# ----------------------------------------------------------------------------- compiled rows
#
# One implementation, compiled: every row (edge sequence) is solved on its own, its edges a
# slice ``lo:hi`` of flat arrays (ragged rows, no padding), and it stops when it is done.


@njit(cache=True)
def _row_setup(S, G, EA, EB, tol_in, A, U, ln, free):
    """Solver form of one row (in place on ``A, U, ln, free``); returns (tol_eff, size).

    Arc-length variables ``s_i in [0, ln_i]`` along unit directions ``U``; zero-length edges
    (relative to the coordinates' magnitude) become fixed nodes at ``a``."""
    n = EA.shape[0]
    scale = 0.0
    for k in range(3):
        scale = max(scale, abs(S[k]), abs(G[k]))
    for i in range(n):
        for k in range(3):
            scale = max(scale, abs(EA[i, k]), abs(EB[i, k]))
    thr = 16.0 * _EPS * max(scale, 1e-300)
    total = 0.0
    for i in range(n):
        d0 = EB[i, 0] - EA[i, 0]
        d1 = EB[i, 1] - EA[i, 1]
        d2 = EB[i, 2] - EA[i, 2]
        li = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        A[i, 0] = EA[i, 0]
        A[i, 1] = EA[i, 1]
        A[i, 2] = EA[i, 2]
        if li > thr:
            free[i] = True
            ln[i] = li
            U[i, 0] = d0 / li
            U[i, 1] = d1 / li
            U[i, 2] = d2 / li
            total += li
        else:
            free[i] = False
            ln[i] = 0.0
            U[i, 0] = 0.0
            U[i, 1] = 0.0
            U[i, 2] = 0.0
    g0 = G[0] - S[0]
    g1 = G[1] - S[1]
    g2 = G[2] - S[2]
    size = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2) + total
    if not size > 0:
        size = max(scale, 1.0)
    return max(tol_in, 8.0 * _EPS * scale), size


@njit(cache=True)
def _chain_into(P, S, G, A, U, s):
    """Polyline points ``P`` (n+2, 3): start, nodes ``a_i + s_i u_i``, goal."""
    n = s.shape[0]
    for k in range(3):
        P[0, k] = S[k]
        P[n + 1, k] = G[k]
    for i in range(n):
        for k in range(3):
            P[i + 1, k] = A[i, k] + s[i] * U[i, k]


@njit(cache=True)
def _length(P, mu):
    """(Smoothed) length ``sum sqrt(|P_{k+1} - P_k|^2 + mu^2)`` of a polyline."""
    f = 0.0
    mu2 = mu * mu
    for j in range(P.shape[0] - 1):
        d0 = P[j + 1, 0] - P[j, 0]
        d1 = P[j + 1, 1] - P[j, 1]
        d2 = P[j + 1, 2] - P[j, 2]
        f += np.sqrt(d0 * d0 + d1 * d1 + d2 * d2 + mu2)
    return f


@njit(cache=True)
def _length_at(P, S, G, A, U, s, mu):
    _chain_into(P, S, G, A, U, s)
    return _length(P, mu)


@njit(cache=True)
def _sweep(P, A, U, ln, free, s):
    """One Gauss-Seidel compensation sweep (eqs. 16-20), in place on ``P`` and ``s``.

    Node i moves to the minimiser of |N_{i-1}(k) N| + |N N_{i+1}(k-1)| on its edge's line,
    clamped to the edge. Returns the largest node move [m]."""
    move = 0.0
    for i in range(s.shape[0]):
        sp = 0.0
        sq = 0.0
        for k in range(3):
            sp += (P[i, k] - A[i, k]) * U[i, k]          # phi of the neighbours along edge i
            sq += (P[i + 2, k] - A[i, k]) * U[i, k]
        rp2 = 0.0
        rq2 = 0.0
        for k in range(3):
            xp = P[i, k] - A[i, k] - sp * U[i, k]
            xq = P[i + 2, k] - A[i, k] - sq * U[i, k]
            rp2 += xp * xp
            rq2 += xq * xq
        rp = np.sqrt(rp2)                                  # their distances from the line
        rq = np.sqrt(rq2)
        den = rp + rq
        s_old = s[i]
        if den > 0.0:
            gam = rp / den                                 # eq. 15
            s_new = (1.0 - gam) * sp + gam * sq            # eq. 16
        else:      # both neighbours on the line: every point between them is optimal; stay
            s_new = min(max(s_old, min(sp, sq)), max(sp, sq))
        if free[i]:
            s_new = min(max(s_new, 0.0), ln[i])
        else:
            s_new = 0.0
        move = max(move, abs(s_new - s_old))
        s[i] = s_new
        for k in range(3):
            P[i + 1, k] = A[i, k] + s_new * U[i, k]
    return move


@njit(cache=True)
def _kink_nodes(P, free, thr, out):
    """Marks in ``out`` the free nodes that (almost) coincide with a free neighbour (closer
    than ``thr``): the length is not smooth there. Returns whether there is any."""
    n = free.shape[0]
    anyk = False
    for i in range(n):
        out[i] = False
    for i in range(n - 1):
        if free[i] and free[i + 1]:
            d0 = P[i + 2, 0] - P[i + 1, 0]
            d1 = P[i + 2, 1] - P[i + 1, 1]
            d2 = P[i + 2, 2] - P[i + 1, 2]
            if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < thr:
                out[i] = True
                out[i + 1] = True
                anyk = True
    return anyk


@njit(cache=True)
def _newton_direction(P, U, free, s, ln, mu, floor, hold, reg_floor, g, p, held, E, lh,
                      Hd, Ho, cp, dp):
    """Projected Newton direction ``p`` on the (smoothed) length, and its gradient ``g``.

    g_i = u_i.(e_{i-1,i} - e_{i,i+1}); H_ii = u_i^T (M_{i-1,i} + M_{i,i+1}) u_i,
    H_{i,i+1} = -u_i^T M_{i,i+1} u_{i+1}, with M = (I - e e^T) / l, e = dP / l and
    l = sqrt(|dP|^2 + mu^2) (mu = 0: the true length). Held (p = 0): fixed nodes, ``hold``,
    and nodes at an edge end that the gradient pushes outward (the active set). The free
    block of the tridiagonal ``(H + reg) p = -g`` is solved by the Thomas algorithm (H is
    positive semidefinite, the regularisation makes it definite)."""
    n = s.shape[0]
    mu2 = mu * mu
    for j in range(n + 1):
        d0 = P[j + 1, 0] - P[j, 0]
        d1 = P[j + 1, 1] - P[j, 1]
        d2 = P[j + 1, 2] - P[j, 2]
        lsm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2 + mu2)
        w = lsm if lsm > 0 else 1.0                        # e = 0 where the segment vanishes
        E[j, 0] = d0 / w
        E[j, 1] = d1 / w
        E[j, 2] = d2 / w
        lh[j] = max(lsm, floor)                            # keeps 1/l finite at kinks
    dmax = 0.0
    for i in range(n):
        ue_in = U[i, 0] * E[i, 0] + U[i, 1] * E[i, 1] + U[i, 2] * E[i, 2]
        ue_out = U[i, 0] * E[i + 1, 0] + U[i, 1] * E[i + 1, 1] + U[i, 2] * E[i + 1, 2]
        g[i] = ue_in - ue_out
        uu = U[i, 0] * U[i, 0] + U[i, 1] * U[i, 1] + U[i, 2] * U[i, 2]
        Hd[i] = max(uu - ue_in * ue_in, 0.0) / lh[i] + max(uu - ue_out * ue_out, 0.0) / lh[i + 1]
        if i + 1 < n:
            uv = U[i, 0] * U[i + 1, 0] + U[i, 1] * U[i + 1, 1] + U[i, 2] * U[i + 1, 2]
            ve = U[i + 1, 0] * E[i + 1, 0] + U[i + 1, 1] * E[i + 1, 1] + U[i + 1, 2] * E[i + 1, 2]
            Ho[i] = -(uv - ue_out * ve) / lh[i + 1]
        tiny = _ACTIVE * ln[i]
        h = (not free[i]) or hold[i] or (s[i] <= tiny and g[i] > 0) or (s[i] >= ln[i] - tiny and g[i] < 0)
        held[i] = h
        if not h:
            dmax = max(dmax, abs(Hd[i]))
    reg = 1e-10 * dmax + reg_floor                        # singular when segments are collinear
    # Thomas algorithm on the free block (held rows are identity rows with zero right side)
    for i in range(n):
        if held[i]:
            diag = 1.0
            rhs = 0.0
        else:
            diag = Hd[i] + reg
            rhs = -g[i]
        lo = Ho[i - 1] if (i > 0 and not held[i] and not held[i - 1]) else 0.0
        up = Ho[i] if (i + 1 < n and not held[i] and not held[i + 1]) else 0.0
        if i > 0:
            den = diag - lo * cp[i - 1]
            rhs = rhs - lo * dp[i - 1]
        else:
            den = diag
        cp[i] = up / den
        dp[i] = rhs / den
    for i in range(n - 1, -1, -1):
        v = dp[i] - (cp[i] * p[i + 1] if i + 1 < n else 0.0)
        p[i] = v
    for i in range(n):
        if held[i] or not np.isfinite(p[i]):
            p[i] = 0.0


@njit(cache=True)
def _newton_phase(S, G, A, U, ln, free, tol, size, s, it0, max_it):
    """Safeguarded projected Newton iterations on one row (updates ``s`` in place).

    Returns (iterations, sweeps, accepted steps, last move, converged); ``it0`` iterations
    were spent before.

    On the true length the row takes the full projected Newton step when the length does
    not increase, and an RCA sweep otherwise. It stops when the Newton step (or the sweep)
    moves no node more than its tolerance, or when the Newton decrement ``-g.p`` is below
    the round-off of the length (the step is then taken and is the last one).

    At a kink (two free nodes together) the Hessian is not the curvature: Newton moves the
    other nodes only, and each iteration ends with an RCA sweep (after snapping nodes that
    lie within the kink radius of an edge end onto it, when that does not lengthen the
    path); the row stops when that no longer moves anything.

    A row that comes near a kink (the first time only) follows the smoothing continuation
    ``mu = 1e-3 size, mu/10, ...`` down to ``1e-12 size`` (Newton with backtracking on
    ``sum sqrt(l^2 + mu^2)``; a level ends when its decrement is below ``1e-3 mu``; the next
    level starts from the linear extrapolation of the last two levels' minimisers in
    ``mu``), then finishes on the true length as above.
    """
    n = s.shape[0]
    P = np.empty((n + 2, 3))
    Q = np.empty((n + 2, 3))
    E = np.empty((n + 1, 3))
    lh = np.empty(n + 1)
    g = np.empty(n)
    p = np.zeros(n)
    Hd = np.empty(n)
    Ho = np.zeros(max(n - 1, 1))
    cp = np.empty(n)
    dp = np.empty(n)
    held = np.empty(n, dtype=np.bool_)
    knodes = np.empty(n, dtype=np.bool_)
    near_n = np.empty(n, dtype=np.bool_)
    hold = np.empty(n, dtype=np.bool_)
    s1 = np.empty(n)
    sb = np.empty(n)
    s_new = np.empty(n)
    s_lvl = np.zeros(n)
    s_pred = np.empty(n)
    mu = 0.0
    tried = False
    has_lvl = False
    iters = it0
    sweeps = 0
    nsteps = 0
    last = 0.0
    conv = False
    while iters < max_it:
        _chain_into(P, S, G, A, U, s)
        kink = _kink_nodes(P, free, _KINK * size, knodes)
        near = _kink_nodes(P, free, _KINK_NEAR * size, near_n)
        if mu == 0 and near and not tried:                # at or heading for a kink: smooth it
            mu = _MU0 * size
            tried = True
            has_lvl = False
        smooth = mu > 0
        at_kink = (not smooth) and kink
        f0 = _length(P, mu)
        for i in range(n):
            hold[i] = knodes[i] and at_kink
        _newton_direction(P, U, free, s, ln, mu, 1e-12 * size, hold, 1e-12 / size,
                          g, p, held, E, lh, Hd, Ho, cp, dp)
        iters += 1
        m1 = 0.0
        dec = 0.0
        for i in range(n):                                 # full projected step
            s1[i] = min(max(s[i] + p[i], 0.0), ln[i])
            m1 = max(m1, abs(s1[i] - s[i]))
            dec += g[i] * (s[i] - s1[i])
        dec = max(dec, 0.0)                                # predicted decrease (decrement)
        f1 = _length_at(Q, S, G, A, U, s1, mu)
        # a decrease below the round-off of f cannot be seen in f: there (deep in Newton's
        # quadratic region) "does not increase" means "not by more than round-off"
        rnd = 4.0 * (n + 2) * _EPS * f0
        ok1 = (f1 <= f0 - _ARMIJO * dec) or (dec <= rnd and f1 <= f0 + rnd)
        tiny = m1 <= (max(tol, 1e-6 * mu) if smooth else tol)
        flat = dec <= (max(rnd, 1e-3 * mu) if smooth else rnd)
        if ok1:
            s_new[:] = s1
            f_new = f1
        else:
            s_new[:] = s
            f_new = f0
        ok = ok1
        if smooth and not ok1 and not tiny and not flat:
            alpha = 1.0                     # smoothed levels: backtrack along the projection arc
            for _k in range(_LINE_SEARCH):
                alpha *= 0.5
                decb = 0.0
                for i in range(n):
                    sb[i] = min(max(s[i] + alpha * p[i], 0.0), ln[i])
                    decb += (s[i] - sb[i]) * g[i]
                decb = max(decb, 0.0)
                fb = _length_at(Q, S, G, A, U, sb, mu)
                if fb <= f0 - _ARMIJO * decb and fb < f0:
                    s_new[:] = sb
                    f_new = fb
                    ok = True
                    break
        if ok:
            nsteps += 1
        done = (not smooth) and (not at_kink) and (tiny or (flat and ok1))
        # true length: an RCA sweep when Newton has no acceptable step, and after every
        # iteration at a kink (the sweep never lengthens the path)
        fallback = (not smooth) and (not done) and ((not ok) or at_kink)
        if fallback:
            if at_kink:
                # kink optima are almost always shared vertices, which RCA (and the smoothed
                # minimisers, O(mu) away) approach only slowly: snap onto the edge end
                thr = _KINK * size
                for i in range(n):
                    v = s_new[i]
                    sb[i] = 0.0 if v < thr else (ln[i] if ln[i] - v < thr else v)
                fs = _length_at(Q, S, G, A, U, sb, 0.0)
                if fs <= f_new + rnd:
                    s_new[:] = sb
            _chain_into(Q, S, G, A, U, s_new)
            _sweep(Q, A, U, ln, free, s_new)
            sweeps += 1
        move = 0.0
        for i in range(n):
            move = max(move, abs(s_new[i] - s[i]))
        if fallback:
            done = move <= tol
        last = max(move, m1) if (done and not ok1 and tiny) else move
        # smoothed rows: a level ends when Newton has converged on it (or cannot progress);
        # the next level starts from the extrapolation of the last two levels' minimisers
        if smooth and (tiny or flat or not ok):
            mu_old = mu
            mu_n = mu_old / _MU_FACTOR
            # no finer smoothing than the tolerance asks for: the true-length finish follows
            if mu_n < max(_MU_MIN * size, tol):
                mu_n = 0.0
            ratio = (mu_old - mu_n) / (mu_old * (_MU_FACTOR - 1.0))
            for i in range(n):
                s_pred[i] = min(max(s_new[i] + (s_new[i] - s_lvl[i]) * ratio, 0.0), ln[i])
            f_end = _length_at(Q, S, G, A, U, s_new, mu_n)
            f_pred = _length_at(Q, S, G, A, U, s_pred, mu_n)
            s_lvl[:] = s_new
            if has_lvl and f_pred <= f_end:
                s_new[:] = s_pred
            has_lvl = True
            mu = mu_n
        s[:] = s_new
        if done:
            conv = True
            break
    return iters - it0, sweeps, nsteps, last, conv


@njit(cache=True, nogil=True)
def _solve_rows(S, G, EA, EB, off, T0, tol, max_it, n_pre, accelerate):
    """RCA (plus the accelerated finish) on every row ``r``: edges ``off[r]:off[r+1]``.

    Returns t (N,), nodes (N, 3), lengths, iterations, sweeps, newton steps, last move and
    converged (per row)."""
    B = off.shape[0] - 1
    N = EA.shape[0]
    A = np.empty((N, 3))
    U = np.empty((N, 3))
    ln = np.empty(N)
    free = np.empty(N, dtype=np.bool_)
    t = np.zeros(N)
    nodes = np.empty((N, 3))
    lengths = np.empty(B)
    iters = np.zeros(B, dtype=np.int64)
    sweeps = np.zeros(B, dtype=np.int64)
    nsteps = np.zeros(B, dtype=np.int64)
    last = np.zeros(B)
    conv = np.zeros(B, dtype=np.bool_)
    for r in range(B):
        lo, hi = off[r], off[r + 1]
        n = hi - lo
        Sr, Gr = S[r], G[r]
        Ar, Ur, lr, fr = A[lo:hi], U[lo:hi], ln[lo:hi], free[lo:hi]
        tol_r, size = _row_setup(Sr, Gr, EA[lo:hi], EB[lo:hi], tol, Ar, Ur, lr, fr)
        s = np.empty(n)
        has_free = False
        for i in range(n):
            s[i] = min(max(T0[lo + i], 0.0), 1.0) * lr[i]
            has_free = has_free or fr[i]
        P = np.empty((n + 2, 3))
        if not has_free:
            conv[r] = True                  # nothing to move (no edges / point edges only)
        else:
            # phase A: RCA sweeps (all of them when not accelerated)
            _chain_into(P, Sr, Gr, Ar, Ur, s)
            for _k in range(n_pre):
                mv = _sweep(P, Ar, Ur, lr, fr, s)
                iters[r] += 1
                sweeps[r] += 1
                last[r] = mv
                if mv <= tol_r:
                    conv[r] = True
                    break
            # phase B: Newton; a row converged at a kink is re-examined
            if accelerate:
                _chain_into(P, Sr, Gr, Ar, Ur, s)
                knodes = np.empty(n, dtype=np.bool_)
                kink = _kink_nodes(P, fr, _KINK * size, knodes)
                if not conv[r] or kink:
                    s_ref = s.copy()
                    f_ref = _length(P, 0.0)
                    ref_conv = conv[r]
                    it, sw, ns, lm, cv = _newton_phase(Sr, Gr, Ar, Ur, lr, fr, tol_r, size, s,
                                                       iters[r], max_it)
                    iters[r] += it
                    sweeps[r] += sw
                    nsteps[r] += ns
                    last[r] = lm
                    conv[r] = cv
                    if _length_at(P, Sr, Gr, Ar, Ur, s, 0.0) > f_ref:
                        s[:] = s_ref            # never return a longer path than phase A's
                        conv[r] = ref_conv or cv
        _chain_into(P, Sr, Gr, Ar, Ur, s)
        lengths[r] = _length(P, 0.0)
        for i in range(n):
            if fr[i]:
                t[lo + i] = s[i] / lr[i]
            for k in range(3):
                nodes[lo + i, k] = P[i + 1, k]
    return t, nodes, lengths, iters, sweeps, nsteps, last, conv


@njit(cache=True, nogil=True)
def _row_at(Sr, Gr, EAr, EBr, T0r, Ar, Ur, lnr, freer):
    """Set up one row (its edges' frames into ``Ar``, ``Ur``, ``lnr``, ``freer``) and return
    its arc-length parameters at ``T0r``, clamped to the edges."""
    _row_setup(Sr, Gr, EAr, EBr, 0.0, Ar, Ur, lnr, freer)
    n = EAr.shape[0]
    s = np.empty(n)
    for i in range(n):
        s[i] = min(max(T0r[i], 0.0), 1.0) * lnr[i]
    return s


@njit(cache=True, nogil=True)
def _sweep_rows(S, G, EA, EB, off, T0):
    """One RCA sweep from parameters ``T0`` on every row; returns the new t (N,)."""
    B = off.shape[0] - 1
    N = EA.shape[0]
    A = np.empty((N, 3))
    U = np.empty((N, 3))
    ln = np.empty(N)
    free = np.empty(N, dtype=np.bool_)
    t = np.zeros(N)
    for r in range(B):
        lo, hi = off[r], off[r + 1]
        n = hi - lo
        s = _row_at(S[r], G[r], EA[lo:hi], EB[lo:hi], T0[lo:hi], A[lo:hi], U[lo:hi], ln[lo:hi], free[lo:hi])
        P = np.empty((n + 2, 3))
        _chain_into(P, S[r], G[r], A[lo:hi], U[lo:hi], s)
        _sweep(P, A[lo:hi], U[lo:hi], ln[lo:hi], free[lo:hi], s)
        for i in range(n):
            if free[lo + i]:
                t[lo + i] = s[i] / ln[lo + i]
    return t


@njit(cache=True, nogil=True)
def _length_rows(S, G, EA, EB, off, T0):
    """Length of every row's polyline at parameters ``T0`` (B,)."""
    B = off.shape[0] - 1
    N = EA.shape[0]
    A = np.empty((N, 3))
    U = np.empty((N, 3))
    ln = np.empty(N)
    free = np.empty(N, dtype=np.bool_)
    out = np.empty(B)
    for r in range(B):
        lo, hi = off[r], off[r + 1]
        n = hi - lo
        s = _row_at(S[r], G[r], EA[lo:hi], EB[lo:hi], T0[lo:hi], A[lo:hi], U[lo:hi], ln[lo:hi], free[lo:hi])
        P = np.empty((n + 2, 3))
        out[r] = _length_at(P, S[r], G[r], A[lo:hi], U[lo:hi], s, 0.0)
    return out


# ----------------------------------------------------------------------------- driver


def _padded_t(t, valid: np.ndarray, name: str) -> np.ndarray:
    B, L = valid.shape
    arr = np.asarray(t, dtype=float)
    if arr.shape == (L,):
        arr = np.broadcast_to(arr, (B, L))
    if arr.shape != (B, L):
        raise InputError(f"rca: {name} must have shape ({L},) or ({B}, {L}), got {arr.shape}")
    return arr


def path_length(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray,
                t: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Length (B,) of L1 -> a_i + t_i (b_i - a_i) -> L2 over the valid edges of each row."""
    S, G, EA, EB, off, valid = _flatten(start, goal, edge_a, edge_b, mask)
    T = np.ascontiguousarray(_padded_t(t, valid, "t")[valid])
    return _length_rows(S, G, EA, EB, off, T)


def rca_sweep(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray,
              t: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """One RCA compensation sweep from edge parameters ``t`` (B, L); returns the new ``t``.

    Exposed so the iteration itself (eqs. 16-22, Theorems 2.1-2.2) can be inspected.
    """
    S, G, EA, EB, off, valid = _flatten(start, goal, edge_a, edge_b, mask)
    T = np.ascontiguousarray(_padded_t(t, valid, "t")[valid])
    out = np.zeros(valid.shape)
    out[valid] = _sweep_rows(S, G, EA, EB, off, T)
    return out


@dataclass
class RaggedRCAResult:
    """Result of :func:`rca_ragged`: row ``r`` owns entries ``offsets[r]:offsets[r + 1]``."""

    t: np.ndarray           # (N,) edge parameters in [0, 1]
    nodes: np.ndarray       # (N, 3) node positions
    lengths: np.ndarray     # (B,) total length L1 -> nodes -> L2
    iterations: np.ndarray  # (B,) compensation sweeps + Newton iterations
    last_step: np.ndarray   # (B,) largest node move in the last sweep / step [m]
    converged: np.ndarray   # (B,) bool
    sweeps: np.ndarray      # (B,)
    newton_steps: np.ndarray  # (B,)


def _check_solver_args(tol: float, max_iterations: int) -> None:
    if max_iterations < 0:
        raise InputError(f"rca: max_iterations must be >= 0, got {max_iterations}")
    if not (tol >= 0 and np.isfinite(tol)):
        raise InputError(f"rca: tol must be a finite number >= 0, got {tol}")


def _run(S, G, EA, EB, off, T0, tol, max_iterations, accelerate) -> RaggedRCAResult:
    if not np.all(np.isfinite(T0)):
        raise InputError("rca: t0 has non-finite entries")
    n_pre = max_iterations if not accelerate else min(_PRE_SWEEPS, max_iterations)
    t, nodes, lengths, iters, sweeps, nsteps, last, conv = _solve_rows(
        S, G, EA, EB, off, np.ascontiguousarray(T0, dtype=float), float(tol), int(max_iterations),
        int(n_pre), bool(accelerate))
    return RaggedRCAResult(t, nodes, lengths, iters, last, conv, sweeps, nsteps)


def rca_ragged(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray,
               offsets: np.ndarray, tol: float = 1e-12, max_iterations: int = 2000,
               accelerate: bool = True, t0: np.ndarray | None = None) -> RaggedRCAResult:
    """:func:`rca_batch` on ragged rows, without padding: row ``r``'s edges are
    ``edge_a[offsets[r]:offsets[r + 1]]`` (N, 3) -> ``edge_b[...]``; ``start``/``goal`` (B, 3)
    or (3,); ``t0`` (N,) (default: edge midpoints). Same solver, same results."""
    _check_solver_args(tol, max_iterations)
    S, G, EA, EB, off = _check_ragged(start, goal, edge_a, edge_b, offsets)
    if t0 is None:
        T0 = np.full(EA.shape[0], 0.5)
    else:
        T0 = np.asarray(t0, dtype=float).reshape(-1)
        if T0.shape != (EA.shape[0],):
            raise InputError(f"rca: t0 must have shape ({EA.shape[0]},), got {T0.shape}")
    return _run(S, G, EA, EB, off, T0, tol, max_iterations, accelerate)


def rca_batch(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray,
              mask: np.ndarray | None = None, tol: float = 1e-12, max_iterations: int = 2000,
              accelerate: bool = True, t0: np.ndarray | None = None) -> RCAResult:
    """Shortest path L1 -> edge_1 -> ... -> edge_n -> L2 for a batch of edge sequences.

    ``edge_a``/``edge_b`` are (B, L, 3); ``mask`` (B, L) marks the valid edges, a prefix of
    each row (shorter sequences are padded at the end; ``None`` = all valid). ``start`` and
    ``goal`` are (B, 3) or a shared (3,). ``tol`` is the absolute node-move tolerance [m]
    (raised to a few ulps of the coordinates' magnitude so it can be met in floating point);
    ``max_iterations`` bounds the sweeps (plus Newton iterations). ``t0`` (B, L) or (L,)
    are starting parameters (default: edge midpoints).

    ``accelerate=False`` is the paper's RCA: compensation sweeps until no node moves more
    than ``tol``. ``accelerate=True`` (default) converges to the same minimiser with a few
    sweeps followed by safeguarded projected Newton steps, and also escapes the kinks where
    node-by-node compensation stalls (see the module docstring). Each row is solved on its
    own by the compiled kernel (padding is dropped first): its result does not depend on
    the batch it came in.
    """
    _check_solver_args(tol, max_iterations)
    S, G, EA, EB, off, valid = _flatten(start, goal, edge_a, edge_b, mask)
    B, L = valid.shape
    T0 = np.full(EA.shape[0], 0.5) if t0 is None else _padded_t(t0, valid, "t0")[valid]
    res = _run(S, G, EA, EB, off, T0, tol, max_iterations, accelerate)
    t = np.zeros((B, L))
    t[valid] = res.t
    # padded entries copy the previous valid point (the last node, or the start)
    chain = np.concatenate([S[:, None, :], np.zeros((B, L, 3))], axis=1)
    chain[:, 1:][valid] = res.nodes
    pos = np.where(valid, np.arange(L)[None, :] + 1, 0)
    src = np.maximum.accumulate(pos, axis=1) if L else pos
    nodes = chain[np.arange(B)[:, None], src]
    return RCAResult(t=t, nodes=nodes, lengths=res.lengths, iterations=res.iterations,
                     last_step=res.last_step, converged=res.converged, sweeps=res.sweeps,
                     newton_steps=res.newton_steps)


def rca(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray, **kw) -> RCAResult:
    """:func:`rca_batch` for one edge sequence: ``edge_a``/``edge_b`` (L, 3); results have B = 1."""
    ea = np.asarray(edge_a, dtype=float).reshape(-1, 3)[None]
    eb = np.asarray(edge_b, dtype=float).reshape(-1, 3)[None]
    st = np.asarray(start, dtype=float).reshape(1, 3)
    gl = np.asarray(goal, dtype=float).reshape(1, 3)
    if "mask" in kw and kw["mask"] is not None:
        kw["mask"] = np.asarray(kw["mask"], dtype=bool).reshape(1, -1)
    if "t0" in kw and kw["t0"] is not None:
        kw["t0"] = np.asarray(kw["t0"], dtype=float).reshape(1, -1)
    return rca_batch(st, gl, ea, eb, **kw)
