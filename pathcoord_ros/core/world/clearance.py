"""Exact clearance: paths measured and tightened against the true configuration space.

With a robot radius ``r`` the planner searches among GROWN pieces
(:meth:`.geometry.ConvexPolyhedron.grown`): polyhedra that contain each original piece's
Minkowski sum with the ball of radius ``r`` and lie within 0.86 % of ``r`` of it along
the rounded edges, but at the rounded corners the few corner bevels overshoot by up to
8.5 % of ``r``. Growing every corner within 1 % too takes some 300-440 planes per piece
instead of 74, and every leg pays for the edges of every piece it meets. So the search
keeps the cheap pieces, and each leg's path is made exact afterwards, here:

- **clearance** (:class:`ExactPieces`): the exact distance from a segment to each
  ORIGINAL convex piece (compiled: the segment clipped by the piece's half-spaces, then
  its end points against the facets and the segment against the edges), with the
  closest points; a path is clear when every segment keeps ``>= r`` from every piece;
- **tightening** (:meth:`ExactPieces.tighten`): the leg found among the grown pieces is
  clear of the true sum (the grown pieces contain it). Where it keeps more than
  ``r`` from what it leans on (a corner bevel's detour, an edge bevel's 0.86 %), its
  inner points are moved to shorten it subject to the exact clearance: sequential
  linearisation, each step the shortest polyline with the same number of points whose
  every segment stays beyond the plane that separates it from each near piece at its
  current closest points, pushed out by ``r`` (planes inside the true free space, so every
  step is clear and no longer than the last), solved by SLSQP within a trust region, then
  the planes taken again at the new closest points. The result is a locally shortest
  polyline of the leg's points against the true rounded obstacles: where it touches, it
  keeps exactly ``r`` (to the solver's tolerance), never less.

A path is only replaced by a clear, shorter one; a leg each of whose bends is held within
``TIGHT`` (1 %) of ``r`` is left as it is (the search's answer already lies on the true
sum there, within that bound).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from .geometry import ConvexPolyhedron

#: A leg each of whose bends is held within this x r of a piece is not tightened (the
#: edge bevels' 0.86 % passes).
TIGHT = 1.01
#: Largest move of a point per tightening step, x r (the trust region).
STEP = 0.25
#: Tightening steps at most, and the relative length gain below which it stops.
MAX_STEPS = 12
GAIN_TOL = 1e-9


@njit(cache=True, nogil=True)
def _seg_seg(a0, a1, b0, b1):
    """Closest points of the segments a0 -> a1 and b0 -> b1: (s, t) parameters."""
    d1 = a1 - a0
    d2 = b1 - b0
    r = a0 - b0
    a = d1 @ d1
    e = d2 @ d2
    f = d2 @ r
    eps = 1e-300
    if a <= eps and e <= eps:
        return 0.0, 0.0
    if a <= eps:
        return 0.0, min(max(f / e, 0.0), 1.0)
    c = d1 @ r
    if e <= eps:
        return min(max(-c / a, 0.0), 1.0), 0.0
    b = d1 @ d2
    den = a * e - b * b
    s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > 1e-14 * a * e else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t = 1.0
        s = min(max((b - c) / a, 0.0), 1.0)
    return s, t


@njit(cache=True, nogil=True)
def _point_piece(x, fn, fo, f0, f1, ea, eb, e0, e1, tol):
    """Distance from ``x`` (outside) to the piece with facets f0..f1 and edges e0..e1, and
    the closest point: a facet whose plane projection lies in the piece, else an edge."""
    best = np.inf
    cp = x.copy()
    for k in range(f0, f1):
        s = fn[k] @ x - fo[k]
        if s <= 0.0 or s >= best:
            continue
        y = x - s * fn[k]
        ok = True
        for j in range(f0, f1):
            if j != k and fn[j] @ y - fo[j] > tol:
                ok = False
                break
        if ok:
            best = s
            cp = y
    for e in range(e0, e1):
        d = eb[e] - ea[e]
        dd = d @ d
        t = 0.0 if dd <= 1e-300 else min(max((x - ea[e]) @ d / dd, 0.0), 1.0)
        y = ea[e] + t * d
        g = np.sqrt(((x - y) ** 2).sum())
        if g < best:
            best = g
            cp = y
    return best, cp


@njit(cache=True, nogil=True)
def _seg_piece(p, q, fn, fo, f0, f1, ea, eb, e0, e1, tol):
    """Distance between the segment p -> q and a convex piece, with the closest points
    (on the segment, on the piece); 0 when the segment meets the piece."""
    d = q - p
    lo, hi = 0.0, 1.0
    for k in range(f0, f1):
        den = fn[k] @ d
        num = fo[k] - fn[k] @ p
        if abs(den) <= 1e-300:
            if num < 0.0:
                lo, hi = 1.0, 0.0
                break
        elif den > 0.0:
            hi = min(hi, num / den)
        else:
            lo = max(lo, num / den)
        if lo > hi:
            break
    if lo <= hi:
        x = p + 0.5 * (lo + hi) * d
        return 0.0, x, x.copy()
    best, cq = _point_piece(p, fn, fo, f0, f1, ea, eb, e0, e1, tol)
    cs = p.copy()
    g, y = _point_piece(q, fn, fo, f0, f1, ea, eb, e0, e1, tol)
    if g < best:
        best, cs, cq = g, q.copy(), y
    for e in range(e0, e1):
        s, t = _seg_seg(p, q, ea[e], eb[e])
        xs = p + s * d
        xe = ea[e] + t * (eb[e] - ea[e])
        g = np.sqrt(((xs - xe) ** 2).sum())
        if g < best:
            best, cs, cq = g, xs, xe
    return best, cs, cq


@njit(cache=True, nogil=True)
def _contacts(P, Q, lo, hi, fn, fo, fs, ea, eb, es, cutoff, tol):
    """Every (segment, piece) pair of P[i] -> Q[i] whose boxes come within ``cutoff``, with
    its exact distance and closest points: (segment, piece, distance, on segment, on piece)."""
    n, m = P.shape[0], lo.shape[0]
    seg = []
    for i in range(n):
        for j in range(m):
            near = True
            for a in range(3):
                smin = min(P[i, a], Q[i, a])
                smax = max(P[i, a], Q[i, a])
                if smin > hi[j, a] + cutoff or smax < lo[j, a] - cutoff:
                    near = False
                    break
            if near:
                seg.append((i, j))
    k = len(seg)
    si = np.empty(k, np.int64)
    pj = np.empty(k, np.int64)
    dist = np.empty(k)
    cs = np.empty((k, 3))
    cq = np.empty((k, 3))
    for c in range(k):
        i, j = seg[c]
        si[c], pj[c] = i, j
        dist[c], cs[c], cq[c] = _seg_piece(P[i], Q[i], fn, fo, fs[j], fs[j + 1], ea, eb, es[j], es[j + 1], tol)
    return si, pj, dist, cs, cq


class ExactPieces:
    """The ORIGINAL convex pieces of a world, stacked for exact clearance queries, and the
    robot radius ``radius`` they must be kept from (see the module docstring)."""

    def __init__(self, pieces: Sequence[ConvexPolyhedron], radius: float) -> None:
        self.radius = float(radius)
        ps = list(pieces)
        self.n = len(ps)
        if ps:
            self.fn = np.ascontiguousarray(np.vstack([p.normals for p in ps]))
            self.fo = np.ascontiguousarray(np.concatenate([p.offsets for p in ps]))
            seg = np.vstack([p.edge_segments for p in ps])
            self.lo = np.ascontiguousarray(np.stack([p.bounds[0] for p in ps]))
            self.hi = np.ascontiguousarray(np.stack([p.bounds[1] for p in ps]))
            size = float(np.linalg.norm(self.hi.max(axis=0) - self.lo.min(axis=0)))
        else:
            self.fn, self.fo, seg = np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2, 3))
            self.lo = self.hi = np.zeros((0, 3))
            size = 1.0
        self.ea = np.ascontiguousarray(seg[:, 0])
        self.eb = np.ascontiguousarray(seg[:, 1])
        self.fs = np.r_[0, np.cumsum([len(p.normals) for p in ps])].astype(np.int64)
        self.es = np.r_[0, np.cumsum([len(p.edges) for p in ps])].astype(np.int64)
        #: facet-membership tolerance of the closest-point search
        self.tol = 1e-12 * max(size, 1e-300)

    def contacts(self, points: np.ndarray, cutoff: float) -> tuple[np.ndarray, ...]:
        """(segment, piece, distance, closest point on the segment, on the piece) for every
        segment of the polyline ``points`` and every piece whose box is within ``cutoff``."""
        x = np.ascontiguousarray(points, dtype=np.float64)
        if self.n == 0 or len(x) < 2:
            z = np.zeros(0)
            return z.astype(np.int64), z.astype(np.int64), z, np.zeros((0, 3)), np.zeros((0, 3))
        return _contacts(np.ascontiguousarray(x[:-1]), np.ascontiguousarray(x[1:]), self.lo, self.hi, self.fn,
                         self.fo, self.fs, self.ea, self.eb, self.es, float(cutoff), self.tol)

    def clearances(self, points: np.ndarray) -> np.ndarray:
        """Per segment of the polyline, its exact distance to the nearest piece within
        ``2 r`` (inf if none is that near)."""
        x = np.asarray(points, dtype=np.float64)
        si, _, d, _, _ = self.contacts(x, 2.0 * self.radius)
        out = np.full(max(len(x) - 1, 0), np.inf)
        np.minimum.at(out, si, d)
        return out

    def tighten(self, points: np.ndarray, slack: float = 0.0) -> np.ndarray | None:
        """A shorter polyline with the same end points and number of points, every segment
        at least ``radius - slack`` from every piece, or None if ``points`` is already tight
        (each bend held within ``TIGHT`` x r) or no shorter clear one was found."""
        r = self.radius
        x = np.array(points, dtype=np.float64)
        if r <= 0 or len(x) < 3 or self.n == 0:
            return None
        reach = STEP * r * math.sqrt(3.0)
        cutoff = r + reach
        si, _, d, _, _ = self.contacts(x, cutoff)
        if len(d) == 0 or float(d.min()) < r - slack:
            return None                        # touching nothing, or not clear to begin with
        per_seg = np.full(len(x) - 1, np.inf)
        np.minimum.at(per_seg, si, d)
        # a bend is held by what its two segments lean on: tight when one of them keeps
        # at most TIGHT r from a piece
        held = np.minimum(per_seg[:-1], per_seg[1:])
        if not np.any(held > TIGHT * r):
            return None
        length0 = _length(x)
        best, best_len = x, length0
        for _ in range(MAX_STEPS):
            y = self._step(best, r, reach, cutoff)
            if y is None:
                break
            got = _length(y)
            si, _, d, _, _ = self.contacts(y, r)
            if len(d) and float(d.min()) < r - slack:
                break                          # the solver's tolerance: keep the last clear one
            gain = best_len - got
            if not gain > 0:
                break
            best, best_len = y, got
            if gain <= GAIN_TOL * length0:
                break
        return best if best_len < length0 else None

    def _step(self, x: np.ndarray, r: float, reach: float, cutoff: float) -> np.ndarray | None:
        """One linearised step (module docstring): the shortest polyline whose inner points
        move at most ``STEP r`` per axis and whose segments stay beyond the separating
        planes of the pieces within ``cutoff``, pushed out by ``r``."""
        from scipy.optimize import minimize

        si, _, d, cs, cq = self.contacts(x, cutoff)
        keep = (d < cutoff) & (d > 1e-12 * r)
        si, d, cs, cq = si[keep], d[keep], cs[keep], cq[keep]
        nrm = (cs - cq) / d[:, None]
        rhs = np.einsum("ij,ij->i", nrm, cq) + r      # n . x >= n . c_piece + r, both ends
        m = len(x) - 2
        rows, b = [], []
        for k in range(len(si)):
            for end in (int(si[k]), int(si[k]) + 1):
                row = np.zeros(3 * m)
                if 1 <= end <= m:
                    row[3 * (end - 1):3 * end] = nrm[k]
                    rows.append(row)
                    b.append(rhs[k])
                # a fixed end point already satisfies its plane (the segment is beyond it)
        A = np.array(rows).reshape(-1, 3 * m)
        bb = np.array(b)
        z0 = x[1:-1].reshape(-1)
        step = STEP * r
        bounds = [(v - step, v + step) for v in z0]
        ends = (x[0], x[-1])
        eps2 = (1e-9 * r) ** 2

        def f(z: np.ndarray) -> tuple[float, np.ndarray]:
            y = np.vstack([ends[0], z.reshape(-1, 3), ends[1]])
            dv = np.diff(y, axis=0)
            ln = np.sqrt((dv * dv).sum(axis=1) + eps2)
            u = dv / ln[:, None]
            g = u[:-1] - u[1:]
            return float(ln.sum()), g.reshape(-1)

        cons = [{"type": "ineq", "fun": lambda z: A @ z - bb, "jac": lambda z: A}] if len(bb) else []
        res = minimize(f, z0, jac=True, method="SLSQP", bounds=bounds, constraints=cons,
                       options={"maxiter": 100, "ftol": 1e-12 * max(_length(x), 1e-300)})
        z = res.x
        if not np.all(np.isfinite(z)):
            return None
        if len(bb):
            z = _feasible(z, z0, A, bb)
            if z is None:
                return None
        return np.vstack([x[0], z.reshape(-1, 3), x[-1]])


@njit(cache=True, nogil=True)
def _farthest(X, fn, fo, ea, eb, tol):
    """The largest distance from the points ``X`` to one piece (facets fn/fo, edges ea/eb)."""
    out = 0.0
    for i in range(X.shape[0]):
        d, _ = _point_piece(X[i], fn, fo, 0, fn.shape[0], ea, eb, 0, ea.shape[0], tol)
        if d > out:
            out = d
    return out


def growth_overshoot(originals: Sequence[ConvexPolyhedron], radius: float) -> float:
    """How far the growths by ``radius`` of ``originals`` reach beyond the true sum at
    most [m]: the largest distance of a grown vertex from its original piece, minus the
    radius (a box: 8.47 % of r, at its corners). 0 without a radius."""
    r = float(radius)
    if r <= 0:
        return 0.0
    worst = 0.0
    for o in originals:
        g = o.grown(r)
        seg = o.edge_segments
        tol = 1e-12 * max(o.diameter, 1e-300)
        worst = max(worst, _farthest(np.ascontiguousarray(g.vertices), np.ascontiguousarray(o.normals),
                                     np.ascontiguousarray(o.offsets), np.ascontiguousarray(seg[:, 0]),
                                     np.ascontiguousarray(seg[:, 1]), tol) - r)
    return max(worst, 0.0)


def _feasible(z: np.ndarray, z0: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """``z`` if it meets ``A z >= b`` (SLSQP stops within its tolerance), else the point of
    the segment from the feasible ``z0`` to it where it last meets them."""
    viol = A @ z - b
    if viol.min() >= 0:
        return z
    # along z0 + t (z - z0): each violated row bounds t (it holds at t = 0)
    dz = A @ (z - z0)
    base = A @ z0 - b
    t = 1.0
    bad = viol < 0
    t = float(np.min(np.where(bad & (dz < 0), base / np.where(dz < 0, -dz, 1.0), 1.0)))
    t = max(0.0, min(1.0, t)) * (1 - 1e-9)
    return z0 + t * (z - z0) if t > 0 else None


def _length(x: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum())
