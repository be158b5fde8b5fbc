"""Thin walls from planar triangles: a surface mesh's planes as few convex polygons.

A building or a piece of furniture exported as a surface is a soup of triangles: every
wall, floor and door frame is many triangles, often not sharing a vertex. The planner
needs convex pieces, and every piece costs every leg its edges, so the triangles of each
plane are merged first:

1. triangles are grouped by their plane (unit normal up to sign, and offset, within a
   tolerance relative to the mesh's size), whether or not they share vertices;
2. in each plane the triangles' union is taken in 2D (shapely, on a grid of 1e-9 x the
   size so that triangles touching along an edge merge): a polygon, possibly with holes
   (windows) and notches (doors);
3. each polygon is split into convex polygons: a constrained Delaunay triangulation of
   the polygon, then Hertel-Mehlhorn merging (drop a diagonal whenever the two polygons
   it separates form a convex one), at most four times the fewest possible pieces;
4. each convex polygon becomes a thin slab (:func:`.seams.wall_polyhedron`).

A door wall of one U-shaped polygon gives three walls (two jambs and a lintel), a wall
with a window four; 2 688 triangles of an office floor give the walls of its planes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..base.errors import ShapeError
from .geometry import ConvexPolyhedron
from .halfspaces import components as _components
from .seams import wall_polyhedron

#: Triangles whose unit normals (up to sign) and offsets / size differ by less than this
#: lie in one plane.
PLANE_TOL = 1e-6
#: The 2D union snaps coordinates to a grid of this x the mesh's size.
GRID_TOL = 1e-9


def triangle_planes(tri: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plane groups of the triangles ``tri`` (T, 3, 3) of non-zero area: a label per
    triangle (-1 for zero-area ones), and per group a unit normal and offset."""
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a2 = np.linalg.norm(cr, axis=1)
    ok = np.flatnonzero(a2 > (1e-12 * size) ** 2)
    lab = np.full(len(tri), -1, dtype=np.int64)
    if not len(ok):
        return lab, np.zeros((0, 3)), np.zeros(0)
    n = cr[ok] / a2[ok, None]
    # one sign per plane: the first clearly non-zero component positive
    first = np.argmax(np.abs(n) > 1e-3, axis=1)
    n *= np.sign(n[np.arange(len(n)), first])[:, None]
    d = np.einsum("ij,ij->i", n, tri[ok].mean(axis=1))
    # exact-ish duplicates first (a wall's many triangles), then the few distinct keys
    # clustered within PLANE_TOL
    key = np.column_stack([n, d / size])
    uk, inv = np.unique(np.round(key / (0.1 * PLANE_TOL)), axis=0, return_inverse=True)
    uk = uk * (0.1 * PLANE_TOL)
    pairs = np.array(sorted(cKDTree(uk).query_pairs(PLANE_TOL)), dtype=np.int64).reshape(-1, 2)
    g = np.unique(_components(len(uk), pairs), return_inverse=True)[1].reshape(-1)[inv.reshape(-1)]
    k = int(g.max()) + 1
    w = a2[ok]
    nrm = np.zeros((k, 3))
    np.add.at(nrm, g, n * w[:, None])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    off = np.bincount(g, weights=np.einsum("ij,ij->i", nrm[g], tri[ok].mean(axis=1)) * w, minlength=k)
    off /= np.bincount(g, weights=w, minlength=k)
    lab[ok] = g
    return lab, nrm, off


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (u, w) with (u, w, n) right-handed."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def convex_partition(poly: object) -> list[np.ndarray]:
    """A shapely Polygon (holes allowed) as convex polygons (each an (k, 2) ring, counter-
    clockwise): constrained Delaunay triangles merged by Hertel-Mehlhorn."""
    import shapely

    tris = shapely.constrained_delaunay_triangles(poly)
    vid: dict[tuple[float, float], int] = {}
    polys: list[list[int] | None] = []
    for t in getattr(tris, "geoms", []):
        c = np.asarray(t.exterior.coords)[:3]
        if abs((c[1, 0] - c[0, 0]) * (c[2, 1] - c[0, 1]) - (c[1, 1] - c[0, 1]) * (c[2, 0] - c[0, 0])) <= 0:
            continue
        ids = [vid.setdefault((float(x), float(y)), len(vid)) for x, y in c]
        if _cross(c[0], c[1], c[2]) < 0:
            ids = ids[::-1]
        polys.append(ids)
    pts = np.array(sorted(vid, key=vid.get), dtype=np.float64).reshape(-1, 2)
    _hertel_mehlhorn(polys, pts)
    return [pts[p] for p in polys if p is not None]


def _cross(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _hertel_mehlhorn(polys: list[list[int] | None], pts: np.ndarray) -> None:
    """Merge, in place, polygons across shared edges (longest first) while the union stays
    convex (merged-away polygons become None)."""
    owner: dict[tuple[int, int], int] = {}
    for k, p in enumerate(polys):
        for a, b in zip(p, p[1:] + p[:1]):
            owner[(a, b)] = k
    inner = [(a, b) for (a, b) in owner if a < b and (b, a) in owner]
    inner.sort(key=lambda e: -float(np.linalg.norm(pts[e[0]] - pts[e[1]])))
    eps = 1e-12 * float(np.ptp(pts, axis=0).max() if len(pts) else 1.0) ** 2
    for a, b in inner:
        i, j = owner.get((a, b)), owner.get((b, a))
        if i is None or j is None or i == j:
            continue
        P, Q = polys[i], polys[j]
        ia, ib = P.index(a), Q.index(b)
        # P runs ... a -> b ...; Q runs ... b -> a ...: the union walks P from b round to a,
        # then Q from a round to b
        p_walk = P[P.index(b):] + P[:P.index(b)]
        q_walk = Q[Q.index(a):] + Q[:Q.index(a)]
        merged = p_walk[:-1] + q_walk[:-1] if p_walk[-1] == a and q_walk[-1] == b else None
        del ia, ib
        if merged is None or not _convex(merged, pts, eps):
            continue
        polys[i], polys[j] = merged, None
        for u, v in zip(merged, merged[1:] + merged[:1]):
            owner[(u, v)] = i
        owner.pop((a, b), None)
        owner.pop((b, a), None)


def _convex(ring: list[int], pts: np.ndarray, eps: float) -> bool:
    c = pts[ring]
    prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
    cr = (c[:, 0] - prev[:, 0]) * (nxt[:, 1] - c[:, 1]) - (c[:, 1] - prev[:, 1]) * (nxt[:, 0] - c[:, 0])
    return bool(np.all(cr >= -eps))


def plane_walls(tri: np.ndarray, name: str, size: float | None = None,
                check: Callable[[], None] | None = None) -> list[ConvexPolyhedron]:
    """Thin walls covering the triangles ``tri`` (T, 3, 3) of a surface: per plane, the
    union of its triangles split into convex polygons (see the module docstring);
    ``check()`` (optional) is called before each plane and may raise."""
    import shapely

    tri = np.asarray(tri, dtype=np.float64).reshape(-1, 3, 3)
    if size is None:
        flat = tri.reshape(-1, 3)
        size = float(np.linalg.norm(flat.max(axis=0) - flat.min(axis=0))) or 1.0
    lab, nrm, off = triangle_planes(tri, size)
    grid = GRID_TOL * size
    out: list[ConvexPolyhedron] = []
    for g in range(len(nrm)):
        if check is not None:
            check()
        u, w = plane_basis(nrm[g])
        t = tri[lab == g]
        uv = np.stack([t @ u, t @ w], axis=-1)                    # (m, 3, 2)
        shapes = shapely.polygons(uv)
        union = shapely.set_precision(shapely.union_all(shapely.set_precision(shapes, grid)), grid)
        for poly in getattr(union, "geoms", [union]):
            if poly.is_empty or poly.geom_type != "Polygon" or poly.area <= (10 * grid) ** 2:
                continue
            for ring in convex_partition(poly):
                pts = ring[:, :1] * u + ring[:, 1:] * w + off[g] * nrm[g]
                try:
                    out.append(wall_polyhedron(pts, name))
                except ShapeError:
                    continue                  # a sliver (collinear after snapping): no wall
    return out
