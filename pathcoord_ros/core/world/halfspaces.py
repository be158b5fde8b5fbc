"""A bounded intersection of half-spaces as the arrays of a convex polyhedron.

Every :class:`.geometry.ConvexPolyhedron` is built here, whatever its source: the
vertices are Qhull's plane intersections (``scipy.spatial.HalfspaceIntersection``),
deduplicated; the facets are the planes through at least three of them, each polygon
ordered by angle in its plane; the edges are the polygon sides shared by two facets;
the offsets the exact support of each facet's own vertices. So vertices, edges and
facets agree to rounding error: an edge lies ON its two facet planes, never a hair
inside, which lets a path run along an edge without being reported as colliding.

:func:`polyhedron_arrays` is the whole construction, in four steps of its own
(:func:`_vertices`, :func:`_facet_rings`, :func:`_edges`, :func:`_fan`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import HalfspaceIntersection, QhullError, cKDTree

from ..base.errors import ShapeError

#: Plane-intersection points closer than this x the shape's size are one vertex.
DEDUPE_TOL = 1e-10


class PolyhedronArrays(NamedTuple):
    """The arrays of a convex polyhedron (see :class:`.geometry.ConvexPolyhedron`)."""

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    edges: np.ndarray
    edge_facets: np.ndarray
    triangles: np.ndarray
    poly_ptr: np.ndarray
    poly_idx: np.ndarray


class _Rings(NamedTuple):
    """Facet polygons as one flat run: facet and vertex per corner, ``starts``/``ends``
    of each facet's run and ``nxt`` the next corner of the same polygon."""

    f_of: np.ndarray
    v_of: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    nxt: np.ndarray


def components(n: int, pairs: np.ndarray) -> np.ndarray:
    """Connected-component labels of ``n`` nodes joined by index ``pairs`` (m, 2)."""
    if len(pairs) == 0:
        return np.arange(n)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def chebyshev_center(n: np.ndarray, b: np.ndarray, name: str) -> np.ndarray:
    """Centre of the largest ball inside ``n @ x <= b`` (linear programme)."""
    from scipy.optimize import linprog

    A = np.column_stack([n, np.ones(len(n))])
    res = linprog(np.array([0, 0, 0, -1.0]), A_ub=A, b_ub=b, bounds=[(None, None)] * 3 + [(0, None)])
    if res.status != 0 or res.x[3] <= 0:
        raise ShapeError(f"obstacle {name!r}: the half-spaces have no interior or are unbounded")
    return res.x[:3]


def polyhedron_arrays(n: np.ndarray, slack: np.ndarray, c: np.ndarray, name: str) -> PolyhedronArrays:
    """The polyhedron ``{x : n @ (x - c) <= slack}`` (n unit rows, slack > 0) as arrays;
    ShapeError naming ``name`` if it is degenerate (flat, unbounded, inconsistent)."""
    if not (np.all(np.isfinite(n)) and np.all(np.isfinite(slack)) and np.all(slack > 0)):
        raise ShapeError(f"obstacle {name!r}: invalid half-spaces")
    n, slack = _tightest(n, slack)
    verts, inc, size = _vertices(n, slack, name)
    rings = _facet_rings(n, verts, inc, size)
    # renumber facets and vertices compactly
    fac_ids = rings.f_of[rings.starts]
    f_new = np.repeat(np.arange(len(fac_ids)), rings.ends - rings.starts)
    used = np.unique(rings.v_of)
    vmap = np.full(len(verts), -1, dtype=np.int64)
    vmap[used] = np.arange(len(used))
    v_new = vmap[rings.v_of]
    verts = verts[used]
    normals = n[fac_ids]
    edges, edge_facets = _edges(v_new, v_new[rings.nxt], f_new, name)
    if len(verts) - len(edges) + len(normals) != 2:
        raise ShapeError(f"obstacle {name!r}: numerically degenerate shape (Euler characteristic)")
    k_cnt = rings.ends - rings.starts
    triangles = _fan(v_new, rings.starts, k_cnt)
    poly_ptr = np.r_[0, np.cumsum(k_cnt)].astype(np.int64)
    # offsets: exact support over the facet's own vertices (consistent to rounding)
    off = np.full(len(normals), -np.inf)
    np.maximum.at(off, f_new, np.einsum("ij,ij->i", verts[v_new], normals[f_new]))
    return PolyhedronArrays(np.ascontiguousarray(verts + c), np.ascontiguousarray(normals), off + normals @ c,
                            edges.astype(np.int64), edge_facets.astype(np.int64), triangles.astype(np.int64),
                            poly_ptr, v_new.astype(np.int64))


def _tightest(n: np.ndarray, slack: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact duplicates (same normal) dropped, keeping the tightest of each."""
    keyn = np.round(n, 12)
    order = np.lexsort((slack, keyn[:, 2], keyn[:, 1], keyn[:, 0]))
    first = np.ones(len(order), dtype=bool)
    first[1:] = np.any(keyn[order][1:] != keyn[order][:-1], axis=1)
    keep = np.sort(order[first])
    return n[keep], slack[keep]


def _vertices(n: np.ndarray, slack: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Qhull's intersection points, deduplicated (a vertex where more than 3 planes meet
    appears once per triangle of the triangulated dual), the (facet, vertex) incidences
    sorted by facet then vertex, and the shape's size."""
    scale0 = float(slack.max())
    try:
        hsi = HalfspaceIntersection(np.column_stack([n, -slack]), np.zeros(3))
    except (QhullError, ValueError) as e:
        msg = str(e).splitlines()[0]
        raise ShapeError(f"obstacle {name!r}: numerically degenerate shape (too thin or flat?): "
                         f"half-space intersection failed ({msg})") from None
    pts = hsi.intersections
    if not np.all(np.isfinite(pts)) or len(pts) < 4:
        raise ShapeError(f"obstacle {name!r}: the shape is unbounded or degenerate")
    size = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if size <= 1e-12 * max(scale0, 1e-300):
        raise ShapeError(f"obstacle {name!r}: degenerate shape")
    pairs = np.array(sorted(cKDTree(pts).query_pairs(DEDUPE_TOL * size)), dtype=np.int64).reshape(-1, 2)
    _, lab = np.unique(components(len(pts), pairs), return_inverse=True)
    nv = int(lab.max()) + 1
    verts = np.zeros((nv, 3))
    np.add.at(verts, lab, pts)
    verts /= np.bincount(lab, minlength=nv)[:, None]
    df = [np.asarray(f, dtype=np.int64) for f in hsi.dual_facets]
    inc_v = np.repeat(lab, [len(f) for f in df])
    inc = np.unique(np.column_stack([np.concatenate(df), inc_v]), axis=0)
    return verts, inc, size


def _runs(f_of: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    starts = np.flatnonzero(np.r_[True, f_of[1:] != f_of[:-1]])
    ends = np.r_[starts[1:], len(f_of)]
    nxt = np.arange(len(f_of)) + 1
    nxt[ends - 1] = starts
    return starts, ends, nxt


def _facet_rings(n: np.ndarray, verts: np.ndarray, inc: np.ndarray, size: float) -> _Rings:
    """The facets (planes through >= 3 distinct vertices) as polygons counter-clockwise
    around their outward normals; facets of (numerically) no area dropped."""
    cnt = np.bincount(inc[:, 0], minlength=len(n))
    good = cnt >= 3
    inc = inc[good[inc[:, 0]]]
    f_of, v_of = inc[:, 0], inc[:, 1]
    fc = np.zeros((len(n), 3))
    np.add.at(fc, f_of, verts[v_of])
    fc[good] /= cnt[good][:, None]
    nn = n[f_of]
    helper = np.where(np.abs(nn[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(nn, helper)
    u /= np.linalg.norm(u, axis=1)[:, None]
    w = np.cross(nn, u)  # (u, w, n) right-handed: increasing angle is CCW seen from outside
    d = verts[v_of] - fc[f_of]
    ang = np.arctan2(np.einsum("ij,ij->i", d, w), np.einsum("ij,ij->i", d, u))
    o = np.lexsort((ang, f_of))
    f_of, v_of = f_of[o], v_of[o]
    starts, ends, nxt = _runs(f_of)
    cr = np.cross(verts[v_of] - fc[f_of], verts[v_of[nxt]] - fc[f_of])
    area = np.add.reduceat(np.einsum("ij,ij->i", cr, n[f_of]), starts) / 2.0
    ok_f = area > (1e-9 * size) ** 2
    if not np.all(ok_f):
        sel = np.repeat(ok_f, ends - starts)
        f_of, v_of = f_of[sel], v_of[sel]
        starts, ends, nxt = _runs(f_of)
    return _Rings(f_of, v_of, starts, ends, nxt)


def _edges(a: np.ndarray, b: np.ndarray, f_new: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Edges from the polygon sides ``a -> b`` of facets ``f_new``: each undirected side
    belongs to exactly two facets (else the shape is degenerate)."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    eo = np.lexsort((hi, lo))
    lo_s, hi_s, f_s = lo[eo], hi[eo], f_new[eo]
    if len(eo) % 2 or np.any(lo_s[0::2] != lo_s[1::2]) or np.any(hi_s[0::2] != hi_s[1::2]):
        raise ShapeError(f"obstacle {name!r}: numerically degenerate shape (facet structure is inconsistent)")
    edge_facets = np.column_stack([f_s[0::2], f_s[1::2]])
    if np.any(edge_facets[:, 0] == edge_facets[:, 1]):
        raise ShapeError(f"obstacle {name!r}: numerically degenerate shape (edge inside a facet)")
    return np.column_stack([lo_s[0::2], hi_s[0::2]]), edge_facets


def _fan(v_new: np.ndarray, starts: np.ndarray, k_cnt: np.ndarray) -> np.ndarray:
    """The fan triangulation (v0, vi, vi+1) of each polygon, outward winding."""
    n_tri = k_cnt - 2
    tri_f = np.repeat(np.arange(len(starts)), n_tri)
    i_in = np.arange(n_tri.sum()) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
    s0 = starts[tri_f]
    return np.column_stack([v_new[s0], v_new[s0 + i_in], v_new[s0 + i_in + 1]])
