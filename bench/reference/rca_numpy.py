"""Recursive Compensation Algorithm (RCA): the shortest path through an ordered edge sequence.

Given a start ``L1``, a goal ``L2`` and an ordered sequence of edges (3D line segments
``a_i -> b_i``), find the nodes ``N_i = a_i + t_i (b_i - a_i)``, ``t_i in [0, 1]``, that
minimise the length of the polyline ``L1 -> N_1 -> ... -> N_n -> L2``. This is the cost
the modified Genetic Algorithm asks for each chromosome (an edge selection), so everything
here is vectorised over a *batch* of edge sequences: one call evaluates a population.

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

from pathcoord_ros.core.base.errors import InputError

__all__ = ["RCAResult", "path_length", "rca", "rca_batch", "rca_matrix", "rca_sweep"]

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


@dataclass
class RCAResult:
    """Result of :func:`rca_batch` for ``B`` edge sequences padded to ``L`` edges.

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


@dataclass
class _Problem:
    """Batch in solver form: arc-length variables ``s_i in [0, ln_i]``, unit directions ``U``.

    Padded edges become fixed points at the goal and zero-length edges fixed points at
    ``a``, so every row is a chain ``P_0 = L1, P_1..P_L, P_{L+1} = L2`` of the same length.
    """

    S: np.ndarray      # (B, 3) start
    G: np.ndarray      # (B, 3) goal
    A: np.ndarray      # (B, L, 3) edge origins (goal for padding)
    U: np.ndarray      # (B, L, 3) unit directions (0 for fixed nodes)
    ln: np.ndarray     # (B, L) edge lengths (0 for fixed nodes)
    free: np.ndarray   # (B, L) bool: the node can move
    valid: np.ndarray  # (B, L) bool: a real edge (not padding)
    nvalid: np.ndarray  # (B,) number of real edges
    tol: np.ndarray    # (B,) effective move tolerance [m]
    size: np.ndarray   # (B,) length scale |L1 L2| + sum of edge lengths [m]


def _as_points(x: np.ndarray, name: str, B: int) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (B, 3))
    if arr.shape != (B, 3):
        raise InputError(f"rca: {name} must have shape (3,) or ({B}, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"rca: {name} has non-finite coordinates")
    return np.array(arr, dtype=float)


def _prepare(start, goal, edge_a, edge_b, mask, tol: float) -> _Problem:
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
    if not (np.all(np.isfinite(ea[valid])) and np.all(np.isfinite(eb[valid]))):
        raise InputError("rca: an edge has non-finite coordinates")
    D = np.where(valid[..., None], eb - ea, 0.0)
    ln = np.sqrt(np.einsum("blk,blk->bl", D, D))
    # coordinate magnitude of the row: sets the round-off floor of the move tolerance
    scale = np.maximum(np.abs(S).max(axis=1), np.abs(G).max(axis=1))
    if L:
        coords = np.where(valid[..., None], np.maximum(np.abs(ea), np.abs(eb)), 0.0)
        scale = np.maximum(scale, coords.max(axis=(1, 2)))
    free = valid & (ln > 16.0 * _EPS * np.maximum(scale, 1e-300)[:, None])
    U = np.where(free[..., None], D / np.where(free, ln, 1.0)[..., None], 0.0)
    ln = np.where(free, ln, 0.0)
    A = np.where(valid[..., None], ea, G[:, None, :])
    size = np.linalg.norm(G - S, axis=1) + ln.sum(axis=1)
    size = np.where(size > 0, size, np.maximum(scale, 1.0))
    tol_eff = np.maximum(float(tol), 8.0 * _EPS * scale)
    return _Problem(S, G, A, U, ln, free, valid, valid.sum(axis=1), tol_eff, size)


def _chain(pb: _Problem, rows, s: np.ndarray) -> np.ndarray:
    """Polyline points (m, L+2, 3) of rows ``rows`` at arc-length coordinates ``s``."""
    N = pb.A[rows] + s[..., None] * pb.U[rows]
    return np.concatenate([pb.S[rows][:, None, :], N, pb.G[rows][:, None, :]], axis=1)


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("...k,...k->...", x, y)


# ----------------------------------------------------------------------------- RCA sweep


def _sweep(P, A, U, ln, free, s, n_hi: int) -> np.ndarray:
    """One Gauss-Seidel compensation sweep (eqs. 16-20), in place on ``P`` and ``s``.

    Returns the largest node move of each row [m].
    """
    move = np.zeros(P.shape[0])
    for i in range(n_hi):
        a = A[:, i]
        u = U[:, i]
        wp = P[:, i] - a                      # N_{i-1}(k), already compensated
        wq = P[:, i + 2] - a                  # N_{i+1}(k-1)
        sp = _dot(wp, u)                      # phi of the neighbours along edge i
        sq = _dot(wq, u)
        xp = wp - sp[:, None] * u
        xq = wq - sq[:, None] * u
        rp = np.sqrt(_dot(xp, xp))            # their distances from edge i's line
        rq = np.sqrt(_dot(xq, xq))
        den = rp + rq
        ok = den > 0.0
        gam = np.where(ok, rp / np.where(ok, den, 1.0), 0.0)    # eq. 15
        s_old = s[:, i]
        s_new = (1.0 - gam) * sp + gam * sq                       # eq. 16
        # both neighbours on the line: every point between them is optimal; stay if possible
        s_new = np.where(ok, s_new, np.clip(s_old, np.minimum(sp, sq), np.maximum(sp, sq)))
        s_new = np.where(free[:, i], np.clip(s_new, 0.0, ln[:, i]), 0.0)
        move = np.maximum(move, np.abs(s_new - s_old))
        s[:, i] = s_new
        P[:, i + 1] = a + s_new[:, None] * u
    return move


def rca_sweep(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray,
              t: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """One RCA compensation sweep from edge parameters ``t`` (B, L); returns the new ``t``.

    Exposed so the iteration itself (eqs. 16-22, Theorems 2.1-2.2) can be inspected.
    """
    pb = _prepare(start, goal, edge_a, edge_b, mask, 0.0)
    rows = np.arange(pb.A.shape[0])
    s = np.clip(np.asarray(t, dtype=float), 0.0, 1.0) * pb.ln
    P = _chain(pb, rows, s)
    _sweep(P, pb.A, pb.U, pb.ln, pb.free, s, pb.A.shape[1])
    return np.where(pb.free, s / np.where(pb.free, pb.ln, 1.0), 0.0)


# ----------------------------------------------------------------------------- Newton


def _seg_lengths(P: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Smoothed segment lengths sqrt(|dP|^2 + mu^2), shape (..., L+1)."""
    d = np.diff(P, axis=-2)
    return np.sqrt(_dot(d, d) + np.asarray(mu)[..., None] ** 2)


def _newton_system(P, U, free, s, ln, mu, floor, hold=None):
    """Gradient, tridiagonal Hessian and held set of the (smoothed) length in ``s``.

    g_i = u_i.(e_{i-1,i} - e_{i,i+1}); H_ii = u_i^T (M_{i-1,i} + M_{i,i+1}) u_i,
    H_{i,i+1} = -u_i^T M_{i,i+1} u_{i+1}, with M = (I - e e^T) / l, e = dP / l and
    l = sqrt(|dP|^2 + mu^2) (mu = 0: the true length). Held: fixed nodes, ``hold``, and
    nodes at an edge end that the gradient pushes outward (the active set).
    """
    d = np.diff(P, axis=1)                                   # (m, L+1, 3)
    lsm = np.sqrt(_dot(d, d) + mu[:, None] ** 2)
    e = d / np.where(lsm > 0, lsm, 1.0)[..., None]          # zero where the segment vanishes
    lh = np.maximum(lsm, floor[:, None])                     # keeps 1/l finite at kinks
    ue_in = _dot(U, e[:, :-1])                               # u_i . e_{i-1,i}
    ue_out = _dot(U, e[:, 1:])                               # u_i . e_{i,i+1}
    g = ue_in - ue_out
    uu = _dot(U, U)
    Hd = np.maximum(uu - ue_in ** 2, 0.0) / lh[:, :-1] + np.maximum(uu - ue_out ** 2, 0.0) / lh[:, 1:]
    # off-diagonal (i, i+1) lives on the segment between nodes i and i+1
    uv = _dot(U[:, :-1], U[:, 1:])
    Ho = -(uv - ue_out[:, :-1] * _dot(U[:, 1:], e[:, 1:-1])) / lh[:, 1:-1]
    tiny = _ACTIVE * ln
    held = ~free | ((s <= tiny) & (g > 0)) | ((s >= ln - tiny) & (g < 0))
    if hold is not None:
        held |= hold
    return g, Hd, Ho, held


def _newton_step(g, Hd, Ho, held, reg_floor) -> np.ndarray:
    """Projected Newton direction: solve the free block of H p = -g (held entries p = 0)."""
    m, L = g.shape
    fr = ~held
    H = np.zeros((m, L, L))
    idx = np.arange(L)
    H[:, idx, idx] = Hd
    if L > 1:
        Ho = np.where(fr[:, :-1] & fr[:, 1:], Ho, 0.0)
        H[:, idx[:-1], idx[1:]] = Ho
        H[:, idx[1:], idx[:-1]] = Ho
    dmax = np.max(np.where(fr, np.abs(Hd), 0.0), axis=1) if L else np.zeros(m)
    reg = 1e-10 * dmax + reg_floor                            # singular when segments are collinear
    diag = np.where(fr, Hd + reg[:, None], 1.0)
    H[:, idx, idx] = diag
    rhs = np.where(fr, -g, 0.0)
    try:
        p = np.linalg.solve(H, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:             # an exactly singular block: solve row by row
        p = np.zeros((m, L))
        for k in range(m):
            p[k] = np.linalg.lstsq(H[k], rhs[k], rcond=None)[0]
    p = np.where(fr & np.isfinite(p), p, 0.0)
    return p


def _kink_nodes(P, free, size) -> np.ndarray:
    """Free nodes (m, L) that (almost) coincide with a free neighbour: f is not smooth there."""
    m, L = free.shape
    out = np.zeros((m, L), dtype=bool)
    if L < 2:
        return out
    d = np.diff(P[:, 1:-1], axis=1)
    short = (np.sqrt(_dot(d, d)) < _KINK * size[:, None]) & free[:, :-1] & free[:, 1:]
    out[:, :-1] |= short
    out[:, 1:] |= short
    return out


def _interior_kink(P, free, size) -> np.ndarray:
    """Rows where two consecutive free nodes (almost) coincide."""
    return _kink_nodes(P, free, size).any(axis=1)


def _newton_phase(pb: _Problem, rows, s, iters, sweeps, nsteps, last, conv, max_it: int) -> None:
    """Safeguarded projected Newton iterations on rows ``rows`` (updates ``s`` etc. in place).

    On the true length a row takes the full projected Newton step when the length does not
    increase, and an RCA sweep otherwise. It stops when the Newton step (or the sweep) moves
    no node more than its tolerance, or when the Newton decrement ``-g.p`` is below the
    round-off of the length (the step is then taken and is the last one).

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
    B, L = s.shape
    mu_all = np.zeros(B)
    tried = np.zeros(B, dtype=bool)          # continuation at most once per row
    s_lvl = np.zeros((B, L))                 # minimiser of the previous smoothing level
    has_lvl = np.zeros(B, dtype=bool)
    idx = np.asarray(rows)
    alphas = 0.5 ** np.arange(1, _LINE_SEARCH + 1)
    zeros = np.zeros(B)
    while idx.size:
        idx = idx[iters[idx] < max_it]
        if not idx.size:
            break
        A, U, ln, free = pb.A[idx], pb.U[idx], pb.ln[idx], pb.free[idx]
        size, tol = pb.size[idx], pb.tol[idx]
        n_hi = int(pb.nvalid[idx].max())
        sc = s[idx]
        P = _chain(pb, idx, sc)
        knodes = _kink_nodes(P, free, size)
        kink = knodes.any(axis=1)
        near = _kink_nodes(P, free, size * (_KINK_NEAR / _KINK)).any(axis=1)
        mu = mu_all[idx]
        start = (mu == 0) & near & ~tried[idx]           # at or heading for a kink: smooth it
        mu = np.where(start, _MU0 * size, mu)
        tried[idx[start]] = True
        has_lvl[idx[start]] = False
        smooth = mu > 0
        at_kink = ~smooth & kink
        f0 = _seg_lengths(P, mu).sum(axis=1)
        g, Hd, Ho, held = _newton_system(P, U, free, sc, ln, mu, 1e-12 * size,
                                         knodes & at_kink[:, None])
        p = _newton_step(g, Hd, Ho, held, 1e-12 / size)
        iters[idx] += 1
        s1 = np.clip(sc + p, 0.0, ln)                          # full projected step
        m1 = np.max(np.abs(s1 - sc), axis=1)
        f1 = _seg_lengths(_chain(pb, idx, s1), mu).sum(axis=1)
        dec = np.maximum(_dot(g, sc - s1), 0.0)                # predicted decrease (decrement)
        # a decrease below the round-off of f cannot be seen in f: there (deep in Newton's
        # quadratic region) "does not increase" means "not by more than round-off"
        rnd = 4.0 * (L + 2) * _EPS * f0
        ok1 = (f1 <= f0 - _ARMIJO * dec) | ((dec <= rnd) & (f1 <= f0 + rnd))
        tiny = m1 <= np.where(smooth, np.maximum(tol, 1e-6 * mu), tol)
        flat = dec <= np.where(smooth, np.maximum(rnd, 1e-3 * mu), rnd)
        s_new = np.where(ok1[:, None], s1, sc)
        f_new = np.where(ok1, f1, f0)
        ok = ok1.copy()
        bad = np.flatnonzero(smooth & ~ok1 & ~tiny & ~flat)
        if bad.size:                          # smoothed levels: backtrack along the projection arc
            ib = idx[bad]
            sb = np.clip(sc[bad, None, :] + alphas[None, :, None] * p[bad, None, :],
                         0.0, ln[bad, None, :])                     # (nb, K, L)
            K = alphas.size
            Pb = np.concatenate([np.broadcast_to(pb.S[ib, None, None, :], (bad.size, K, 1, 3)),
                                 pb.A[ib, None] + sb[..., None] * pb.U[ib, None],
                                 np.broadcast_to(pb.G[ib, None, None, :], (bad.size, K, 1, 3))], axis=2)
            fb = _seg_lengths(Pb, np.repeat(mu[bad, None], K, axis=1)).sum(axis=2)
            decb = np.maximum(np.einsum("bkl,bl->bk", sc[bad, None, :] - sb, g[bad]), 0.0)
            accb = (fb <= f0[bad, None] - _ARMIJO * decb) & (fb < f0[bad, None])
            anyb = accb.any(axis=1)
            first = np.argmax(accb, axis=1)
            good = bad[anyb]
            s_new[good] = sb[anyb, first[anyb]]
            f_new[good] = fb[anyb, first[anyb]]
            ok[good] = True
        nsteps[idx] += ok
        done = ~smooth & ~at_kink & (tiny | (flat & ok1))
        # true length: an RCA sweep when Newton has no acceptable step, and after every
        # iteration at a kink (the sweep never lengthens the path)
        fb_rows = np.flatnonzero(~smooth & ~done & (~ok | at_kink))
        if fb_rows.size:
            sf = s_new[fb_rows].copy()
            snap = np.flatnonzero(at_kink[fb_rows])
            if snap.size:
                # kink optima are almost always shared vertices, which RCA (and the smoothed
                # minimisers, O(mu) away) approach only slowly: snap onto the edge end
                r = fb_rows[snap]
                thr = _KINK * size[r, None]
                sr = sf[snap]
                ss = np.where(sr < thr, 0.0, np.where(ln[r] - sr < thr, ln[r], sr))
                fs = _seg_lengths(_chain(pb, idx[r], ss), zeros[: r.size]).sum(axis=1)
                take = fs <= f_new[r] + rnd[r]
                sf[snap[take]] = ss[take]
            Pf = _chain(pb, idx[fb_rows], sf)
            _sweep(Pf, A[fb_rows], U[fb_rows], ln[fb_rows], free[fb_rows], sf, n_hi)
            s_new[fb_rows] = sf
            sweeps[idx[fb_rows]] += 1
        move = np.max(np.abs(s_new - sc), axis=1)
        if fb_rows.size:
            done[fb_rows] = move[fb_rows] <= tol[fb_rows]
        last[idx] = np.where(done & ~ok1 & tiny, np.maximum(move, m1), move)
        # smoothed rows: a level ends when Newton has converged on it (or cannot progress);
        # the next level starts from the extrapolation of the last two levels' minimisers
        lv = np.flatnonzero(smooth & (tiny | flat | ~ok))
        if lv.size:
            r = idx[lv]
            mu_old = mu[lv]
            mu_new = mu_old / _MU_FACTOR
            # no finer smoothing than the tolerance asks for: the true-length finish follows
            mu_new = np.where(mu_new < np.maximum(_MU_MIN * size[lv], tol[lv]), 0.0, mu_new)
            s_end = s_new[lv]
            ratio = (mu_old - mu_new) / (mu_old * (_MU_FACTOR - 1.0))
            s_pred = np.clip(s_end + (s_end - s_lvl[r]) * ratio[:, None], 0.0, ln[lv])
            f_end = _seg_lengths(_chain(pb, r, s_end), mu_new).sum(axis=1)
            f_pred = _seg_lengths(_chain(pb, r, s_pred), mu_new).sum(axis=1)
            use = has_lvl[r] & (f_pred <= f_end)
            s_new[lv[use]] = s_pred[use]
            s_lvl[r] = s_end
            has_lvl[r] = True
            mu[lv] = mu_new
        mu_all[idx] = mu
        s[idx] = s_new
        conv[idx[done]] = True
        idx = idx[~done]


# ----------------------------------------------------------------------------- driver


def path_length(start: np.ndarray, goal: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray,
                t: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Length (B,) of L1 -> a_i + t_i (b_i - a_i) -> L2 over the valid edges of each row."""
    pb = _prepare(start, goal, edge_a, edge_b, mask, 0.0)
    rows = np.arange(pb.A.shape[0])
    s = np.clip(np.asarray(t, dtype=float), 0.0, 1.0) * pb.ln
    return _seg_lengths(_chain(pb, rows, s), np.zeros(rows.size)).sum(axis=1)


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
    node-by-node compensation stalls (see the module docstring).
    """
    if max_iterations < 0:
        raise InputError(f"rca: max_iterations must be >= 0, got {max_iterations}")
    if not (tol >= 0 and np.isfinite(tol)):
        raise InputError(f"rca: tol must be a finite number >= 0, got {tol}")
    pb = _prepare(start, goal, edge_a, edge_b, mask, tol)
    B, L, _ = pb.A.shape
    if t0 is None:
        t_init = np.full((B, L), 0.5)
    else:
        t_init = np.asarray(t0, dtype=float)
        if t_init.shape == (L,):
            t_init = np.broadcast_to(t_init, (B, L))
        if t_init.shape != (B, L):
            raise InputError(f"rca: t0 must have shape ({L},) or ({B}, {L}), got {t_init.shape}")
        if not np.all(np.isfinite(t_init)):
            raise InputError("rca: t0 has non-finite entries")
    s = np.clip(t_init, 0.0, 1.0) * pb.ln
    iters = np.zeros(B, dtype=int)
    sweeps = np.zeros(B, dtype=int)
    nsteps = np.zeros(B, dtype=int)
    last = np.zeros(B)
    conv = np.zeros(B, dtype=bool)
    has_free = pb.free.any(axis=1)
    conv[~has_free] = True                       # nothing to move (no edges / point edges only)

    # --- phase A: RCA sweeps (all of them when not accelerated)
    n_sweeps = max_iterations if not accelerate else min(_PRE_SWEEPS, max_iterations)
    idx = np.flatnonzero(has_free)
    if idx.size and n_sweeps > 0:
        P = _chain(pb, idx, s[idx])
        sa = s[idx].copy()
        A, U, ln, free = pb.A[idx], pb.U[idx], pb.ln[idx], pb.free[idx]
        n_hi = int(pb.nvalid[idx].max())
        for _ in range(n_sweeps):
            mv = _sweep(P, A, U, ln, free, sa, n_hi)
            iters[idx] += 1
            sweeps[idx] += 1
            last[idx] = mv
            done = mv <= pb.tol[idx]
            if done.any():
                s[idx[done]] = sa[done]
                conv[idx[done]] = True
                keep = ~done
                idx, P, sa, A, U, ln, free = (x[keep] for x in (idx, P, sa, A, U, ln, free))
                if not idx.size:
                    break
                n_hi = int(pb.nvalid[idx].max())
        s[idx] = sa

    # --- phase B: Newton (accelerated only); rows converged at a kink are re-examined
    if accelerate:
        rows = np.flatnonzero(has_free)
        if rows.size:
            kink = _interior_kink(_chain(pb, rows, s[rows]), pb.free[rows], pb.size[rows])
            work = rows[~conv[rows] | kink]
            if work.size:
                s_ref = s[work].copy()
                f_ref = _seg_lengths(_chain(pb, work, s_ref), np.zeros(work.size)).sum(axis=1)
                ref_conv = conv[work].copy()
                conv[work] = False
                _newton_phase(pb, work, s, iters, sweeps, nsteps, last, conv, max_iterations)
                f_new = _seg_lengths(_chain(pb, work, s[work]), np.zeros(work.size)).sum(axis=1)
                worse = f_new > f_ref
                if worse.any():                   # never return a longer path than phase A's
                    s[work[worse]] = s_ref[worse]
                    conv[work[worse]] = ref_conv[worse] | conv[work[worse]]

    # --- results
    t = np.where(pb.free, s / np.where(pb.free, pb.ln, 1.0), 0.0)
    rows = np.arange(B)
    P = _chain(pb, rows, s)
    lengths = _seg_lengths(P, np.zeros(B)).sum(axis=1)
    nodes = P[:, 1:-1].copy()
    if L:
        # padded entries copy the previous valid point (the last node, or the start)
        pos = np.where(pb.valid, np.arange(L)[None, :] + 1, 0)
        src = np.maximum.accumulate(pos, axis=1)
        nodes = P[rows[:, None], src]
    return RCAResult(t=t, nodes=nodes, lengths=lengths, iterations=iters, last_step=last,
                     converged=conv, sweeps=sweeps, newton_steps=nsteps)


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
