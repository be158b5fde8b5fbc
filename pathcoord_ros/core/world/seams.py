"""Seams: where two solids touch face to face, no path may pass between them.

Two convex obstacles (separate obstacles, or pieces of one decomposed mesh) that touch
along a face leave a zero-width slit. Per obstacle, a segment lying in that slit only
touches each of them, so the plain half-space test (``World``) finds it free; but it
runs in the interior of their UNION, through what is one solid. This module finds those
face contacts and answers, batched, which segments (or points) lie in one:

- ``face_contacts``: pairs of facets of two obstacles in one plane with opposite
  normals, whose obstacles' boxes meet (a contact polygon may be empty; the segment test
  decides on the actual faces);
- ``segments_in_seams``: segments lying in a contact plane over a length > tol with the
  middle of their common part in the relative interior of BOTH faces: the part common
  to a segment and two convex faces is one interval of a convex polygon, and if its
  middle is on the polygon's boundary the whole interval is (sliding along an edge of
  the contact, or along ONE face, stays allowed);
- ``points_in_seams``: points in the relative interior of both faces of a contact.

Zero-thickness walls (flat polygons of surface meshes) are solids here too:
``wall_polyhedron`` makes a flat polygon a slab of half-thickness ``WALL_HALF_THICKNESS``
x its size, so that every part of the planner (clipping, edges, growth by the robot
radius, seams where walls meet at a room's corner or stand on a floor) treats it as a
thin solid wall that no segment may cross; grown by the robot radius r it contains the
slab polygon + B(r).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..base.errors import ShapeError
from .geometry import ConvexPolyhedron
from .spatial import overlapping_boxes

#: Half-thickness of the slab standing for a zero-thickness wall, relative to the wall's
#: size (its bounding-box diagonal). Paths keep this much clearance from a wall at r = 0.
WALL_HALF_THICKNESS = 1e-6

Contact = tuple[int, int, int, int]


class Solids(Protocol):
    """What this module needs of the stacked world (:class:`.world.World` is one): the
    obstacles' boxes and facet planes, the clip interval of a segment by one obstacle, and
    the point-in-solid test. Declared here so that the world may use the seams without
    the seams depending on the world."""

    tol: float
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    facet_normals: np.ndarray
    facet_offsets: np.ndarray
    facet_start: np.ndarray
    n_obstacles: int
    seams: list[Contact]

    def _interval(self, j: int, P: np.ndarray, D: np.ndarray, shrink: float) -> tuple[np.ndarray, np.ndarray]: ...

    def points_inside(self, X: Any) -> np.ndarray: ...


def face_contacts(world: Solids) -> list[Contact]:
    """Pairs of obstacles that touch face to face: ``(j, f, k, g)`` with facet f of j and
    facet g of k in one plane (offsets within ``world.tol``), normals opposite; global
    facet indices, j < k."""
    out: list[Contact] = []
    t = world.tol
    lo, hi = world.aabb_min, world.aabb_max
    N, b = world.facet_normals, world.facet_offsets
    ia, jb = overlapping_boxes(lo, hi, lo, hi, pad=t)
    sel = jb > ia
    ia, jb = ia[sel], jb[sel]
    o = np.lexsort((jb, ia))
    ia, jb = ia[o], jb[o]
    sp = np.searchsorted(ia, np.arange(world.n_obstacles + 1))
    for j in range(world.n_obstacles):
        near = jb[sp[j]:sp[j + 1]]
        if not len(near):
            continue
        fj = np.arange(world.facet_start[j], world.facet_start[j + 1])
        for k in near:
            fk = np.arange(world.facet_start[k], world.facet_start[k + 1])
            opp = (N[fj] @ N[fk].T < -1 + 1e-12) & (np.abs(b[fj][:, None] + b[fk][None, :]) <= t)
            for a, c in zip(*np.nonzero(opp)):
                out.append((j, int(fj[a]), int(k), int(fk[c])))
    return out


def on_face(world: Solids, j: int, f: int, X: np.ndarray) -> np.ndarray:
    """Points of X within tol of obstacle j's facet f and strictly inside (by more than
    tol) all its other facets: in the relative interior of that face."""
    f0, f1 = world.facet_start[j], world.facet_start[j + 1]
    g = world.facet_offsets[f0:f1] - X @ world.facet_normals[f0:f1].T  # slack per facet
    me = f - f0
    ok = np.abs(g[:, me]) <= world.tol
    g[:, me] = np.inf
    return ok & np.all(g > world.tol, axis=1)


def segments_in_seams(world: Solids, P: np.ndarray, Q: np.ndarray, idx: np.ndarray,
                      contacts: list[Contact] | None = None) -> list[tuple[np.ndarray, int, int]]:
    """Of the segments ``P[idx] -> Q[idx]``, those lying in a seam over a length > tol;
    returns ``(segment indices, j, k)`` per contact that blocks some."""
    out = []
    t = world.tol
    if contacts is None:
        contacts = world.seams
    for j, f, k, g in contacts:
        if not len(idx):
            break
        lo = np.maximum(world.aabb_min[j], world.aabb_min[k]) - t
        hi = np.minimum(world.aabb_max[j], world.aabb_max[k]) + t
        n, b = world.facet_normals[f], world.facet_offsets[f]
        p, q = P[idx], Q[idx]
        sel = (
            np.all(np.minimum(p, q) <= hi, axis=1)
            & np.all(np.maximum(p, q) >= lo, axis=1)
            & (np.abs(p @ n - b) <= t)
            & (np.abs(q @ n - b) <= t)
        )
        ii = idx[sel]
        if not len(ii):
            continue
        p, d = P[ii], Q[ii] - P[ii]
        # Parameter intervals of the segment inside the CLOSED obstacles (tol-expanded).
        lj, hj = world._interval(j, p, d, -t)
        lk, hk = world._interval(k, p, d, -t)
        s0, s1 = np.maximum(lj, lk), np.minimum(hj, hk)
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        with np.errstate(invalid="ignore"):
            long_ = (s1 - s0) * length > t
        mid = p + np.where(long_, (s0 + s1) / 2.0, 0.0)[:, None] * d
        hit = long_ & on_face(world, j, f, mid) & on_face(world, k, g, mid)
        edge = np.flatnonzero(long_ & ~hit)
        if len(edge):                    # on the contact's boundary: covered all around?
            hit[edge[_covered_around(world, mid[edge], d[edge])]] = True
        if hit.any():
            out.append((ii[hit], j, k))
    return out


#: Probe distance of ``_covered_around``, in units of the world's tolerance.
_PROBE = 1e3


def _covered_around(world: Solids, X: np.ndarray, D: np.ndarray, n: int = 8) -> np.ndarray:
    """Whether each point X[i] is surrounded, in the plane perpendicular to D[i], by
    obstacles: all ``n`` probe points at distance ``_PROBE * tol`` lie inside one (or in a
    seam). A segment in the boundary of a face contact, where more than two solids meet
    along a line (four boxes around one edge), runs inside their union exactly then."""
    u = D / np.linalg.norm(D, axis=1)[:, None]
    a = np.where(np.abs(u[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(u, e1)
    r = _PROBE * world.tol
    ang = 2 * np.pi * (np.arange(n) + 0.5) / n
    ring = np.cos(ang)[None, :, None] * e1[:, None, :] + np.sin(ang)[None, :, None] * e2[:, None, :]
    probes = X[:, None, :] + r * ring
    inside = world.points_inside(probes.reshape(-1, 3)) >= 0
    return inside.reshape(len(X), n).all(axis=1)


def points_in_seams(world: Solids, X: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """``owner`` (index of the obstacle containing each point, -1 if none) with the
    points free so far but lying in a seam set to the seam's first obstacle."""
    res = owner.copy()
    for j, f, k, g in world.seams:
        free = np.flatnonzero(res < 0)
        if not len(free):
            break
        seam = on_face(world, j, f, X[free]) & on_face(world, k, g, X[free])
        res[free[seam]] = j
    return res


# ---------------------------------------------------------------------- walls
def polygon_plane(points: Any, name: str) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane of a flat point set: unit normal n, offset b (n . x = b) and the points'
    in-plane convex hull (counter-clockwise about n), or ShapeError if not flat-but-2D."""
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < 3:
        raise ShapeError(f"obstacle {name!r}: a wall needs at least 3 points")
    c = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - c, full_matrices=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise ShapeError(f"obstacle {name!r}: degenerate wall, the points are collinear")
    u, w, n = vt[0], vt[1], vt[2]
    uv = np.column_stack([(p - c) @ u, (p - c) @ w])
    try:
        hull = ConvexHull(uv)
    except (QhullError, ValueError) as e:
        raise ShapeError(f"obstacle {name!r}: wall outline failed ({str(e).splitlines()[0]})") from None
    ring = p[hull.vertices]                      # counter-clockwise in (u, w), n = u x w
    if np.dot(np.cross(u, w), n) < 0:
        ring = ring[::-1]
    return n, float(n @ c), ring


def wall_polyhedron(points: Any, name: str, half_thickness: float | None = None) -> ConvexPolyhedron:
    """A flat (zero-thickness) convex polygon as a thin solid: the slab
    ``{x : |n . x - b| <= h, x within h of the polygon in its plane}`` with
    ``h = half_thickness`` (default WALL_HALF_THICKNESS x the polygon's size). It contains
    the polygon, so paths that avoid it never cross the wall."""
    n, b, ring = polygon_plane(points, name)
    size = float(np.linalg.norm(ring.max(axis=0) - ring.min(axis=0)))
    h = WALL_HALF_THICKNESS * size if half_thickness is None else float(half_thickness)
    if not h > 0:
        raise ShapeError(f"obstacle {name!r}: wall half-thickness must be > 0")
    side = np.roll(ring, -1, axis=0) - ring
    m = np.cross(side, n)                        # outward in-plane normals (ring CCW about n)
    m /= np.linalg.norm(m, axis=1)[:, None]
    off = np.einsum("ij,ij->i", m, ring) + h
    normals = np.vstack([n, -n, m])
    offsets = np.concatenate([[b + h, -b + h], off])
    return ConvexPolyhedron.from_halfspaces(normals, offsets, name, ring.mean(axis=0))
