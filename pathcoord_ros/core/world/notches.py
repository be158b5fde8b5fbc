"""Closed solids as convex pieces that keep their cavities.

A CAD solid (a shelving rack, a cabinet) comes as the boundary of a union: big triangles
spanning whole faces, one closed surface. Its convex pieces must contain the solid and
leave the free space free (a goal in a bay stays a goal). Two ways, the exact one first:

- **notch cutting** (:func:`exact_pieces`): while a piece has a face whose plane cuts it
  (vertices beyond the plane: the piece is not convex there), split the piece by that plane
  (the largest such face first), with manifold3d's robust booleans in double precision.
  Only the planes of the solid's own faces are used, so a solid of flat faces (every CAD
  solid of boxes and panels) ends in pieces that are exactly its convex parts, whose union
  is the solid. Curved solids would need a cut per facet: past ``MAX_SPLITS`` splits the
  cutting gives up (None);
- **clipped approximate parts** (:func:`clipped_parts`): CoACD's convex parts, each
  intersected with the solid (they bulge out of it; some are slivers) and replaced by the
  hull of what is left, degenerate ones dropped. The hull of a clipped part still bulges
  where the part's own piece of the solid is not convex, by at most CoACD's concavity.

manifold3d leaves zero-volume sheets where a cut runs along a face (opposite coplanar
faces); they are dropped before a piece's vertices are taken.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

#: Relative tolerance (x the solid's size) of the cuts: a vertex beyond a plane by less
#: is on it.
CUT_TOL = 1e-7
#: Notch cutting gives up after this many splits (a curved solid).
MAX_SPLITS = 96
#: ... or when the solid has more distinct face planes than this that cut it.
MAX_NOTCH_PLANES = 400


def _manifold(v: np.ndarray, f: np.ndarray) -> Any:
    import manifold3d

    return manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.ascontiguousarray(v, dtype=np.float64),
                                                 tri_verts=np.ascontiguousarray(f, dtype=np.uint32)))


def _arrays(m: Any) -> tuple[np.ndarray, np.ndarray]:
    g = m.to_mesh64()
    return np.asarray(g.vert_properties, dtype=np.float64)[:, :3], np.asarray(g.tri_verts, dtype=np.int64)


def face_planes(v: np.ndarray, f: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The distinct planes of a closed mesh's reliable faces (not slivers): unit normals,
    offsets, total areas, and the vertices of the faces that are not zero-volume sheets
    (a plane used by faces of both orientations)."""
    tol = CUT_TOL * size
    tri = v[f]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a2 = np.linalg.norm(cr, axis=1)
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    ok = np.flatnonzero(a2 > 1e3 * tol * longest)           # height > 1e3 tol: the normal is sound
    n = cr[ok] / a2[ok, None]
    d = np.einsum("ij,ij->i", n, tri[ok, 0])
    key = np.round(np.column_stack([n, d / size]) * 1e6).astype(np.int64)
    uk, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    area = np.bincount(inv, weights=a2[ok], minlength=len(uk))
    opposite = {tuple(k) for k in (-uk).tolist()}
    sheet = np.array([tuple(k) in opposite for k in uk.tolist()], dtype=bool)
    verts = v[np.unique(f[ok[~sheet[inv]]])] if len(ok) else v
    keep = ~sheet
    return n[first][keep], d[first][keep], area[keep], verts


def exact_pieces(v: np.ndarray, f: np.ndarray, max_splits: int = MAX_SPLITS,
                 deadline_check: Any = None) -> list[np.ndarray] | None:
    """The convex pieces of the closed, outward-wound mesh ``(v, f)`` by notch cutting (see
    the module docstring), each as its vertices; None when the solid needs more than
    ``max_splits`` splits (curved) or manifold3d cannot read it. ``deadline_check()``
    (optional) is called before each split and may raise."""
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    tol = CUT_TOL * size
    on, od, _, _ = face_planes(v, f, size)
    reach = _reach(v, on, od)
    if int(np.count_nonzero(reach > tol)) > MAX_NOTCH_PLANES:
        return None
    tree = cKDTree(np.column_stack([on, od / size]))
    solid = _manifold(v, f)
    if solid.status().name != "NoError" or solid.volume() <= 0:
        return None
    todo, out, splits = [solid], [], 0
    while todo:
        piece = todo.pop()
        pv, pf = _arrays(piece)
        plane, verts = _cut_plane(pv, pf, size, on, od, tree)
        if plane is None:
            out.append(verts)
            continue
        splits += 1
        if splits > max_splits:
            return None
        if deadline_check is not None:
            deadline_check()
        for half in piece.split_by_plane(plane[0].tolist(), float(plane[1])):
            todo.extend(c for c in half.simplify(tol).decompose() if c.volume() > tol * size * size)
    return out


def _reach(verts: np.ndarray, n: np.ndarray, d: np.ndarray, block: int = 4_000_000) -> np.ndarray:
    """How far ``verts`` reach beyond each plane ``n . x = d`` (in blocks of bounded memory)."""
    out = np.empty(len(n))
    step = max(1, block // max(1, len(verts)))
    for i in range(0, len(n), step):
        out[i:i + step] = (verts @ n[i:i + step].T - d[i:i + step]).max(axis=0)
    return out


def _cut_plane(pv: np.ndarray, pf: np.ndarray, size: float, on: np.ndarray, od: np.ndarray,
               tree: cKDTree) -> tuple[tuple[np.ndarray, float] | None, np.ndarray]:
    """The solid's face plane to cut this piece by (the largest face of the piece whose
    plane cuts it, snapped to the solid's own plane), or None if it is convex; and the
    piece's vertices (sheets dropped)."""
    n, d, area, verts = face_planes(pv, pf, size)
    if not len(n):
        return None, verts
    dist, j = tree.query(np.column_stack([n, d / size]), distance_upper_bound=1e-5)
    hit = np.isfinite(dist)
    if not hit.any():
        return None, verts
    jn, jd = on[j[hit]], od[j[hit]]
    cut = _reach(verts, jn, jd) > CUT_TOL * size
    if not cut.any():
        return None, verts
    i = int(np.argmax(np.where(cut, area[hit], 0.0)))
    return (jn[i], float(jd[i])), verts


def clipped_parts(v: np.ndarray, f: np.ndarray, parts: list[np.ndarray],
                  check: Any = None) -> list[np.ndarray]:
    """CoACD's convex parts (vertex arrays) intersected with the closed mesh ``(v, f)``:
    the vertices of what is left of each (sheets dropped), degenerate parts dropped. A
    part manifold3d cannot intersect is kept as it is (conservative). ``check()``
    (optional) is called before each part and may raise."""
    from scipy.spatial import ConvexHull, QhullError

    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    solid = _manifold(v, f)
    if solid.status().name != "NoError":
        return parts
    import manifold3d

    out = []
    for pv in parts:
        if check is not None:
            check()
        try:
            hull = manifold3d.Manifold.hull_points(np.asarray(pv, dtype=np.float64))
            cut = hull ^ solid
        except Exception:  # noqa: BLE001 - a degenerate part: keep it
            out.append(pv)
            continue
        if cut.volume() <= CUT_TOL * size ** 3:
            continue
        cv, cf = _arrays(cut)
        verts = face_planes(cv, cf, size)[3]
        try:
            if ConvexHull(verts).volume <= CUT_TOL * size ** 3:
                continue
        except (QhullError, ValueError):
            continue
        out.append(verts)
    return out
