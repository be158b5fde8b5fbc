"""Convex polyhedral obstacles: one immutable class, ``ConvexPolyhedron``.

The planner (after the paper's Recursive Compensation Algorithm) needs, per obstacle,
its TRUE facets as half-spaces ``normals @ x <= offsets`` and its TRUE edges (edges
between two distinct facets: a box has 12, not the 18 of a triangulation), since the
shortest path between two goals bends only on obstacle edges. Everything is stored as
flat numpy arrays, trimesh style, and derived data is computed once.

Every polyhedron is built the same way, whatever the source (points, a box, a mesh, a
sphere, a grown obstacle): from a set of half-spaces, whose intersection is computed
with Qhull (``scipy.spatial.HalfspaceIntersection``). The vertices are then exact
intersections of the facet planes, so vertices, edges and facets agree to rounding
error — an edge of the polyhedron lies ON its two facet planes, never a hair inside,
which is what lets a path run along an edge without being reported as colliding.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Hashable, Sequence
from functools import cached_property
from types import SimpleNamespace
from typing import Any, TypeVar

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..base.errors import ShapeError
from .halfspaces import chebyshev_center as _chebyshev_center
from .halfspaces import components as _components
from .halfspaces import polyhedron_arrays
from .meshfile import read_mesh_file  # noqa: F401 - the mesh files are read through this module too

# Relative tolerances (times the shape's size).
_MERGE_TOL = 1e-6  # coplanar hull triangles (normal + offset/size) are one facet below this
_FLAT_TOL = 1e-5  # smallest/largest principal extent below this: flat or collinear input

# Above this many facets a mesh hull is replaced by a conservative simplification.
DEFAULT_MAX_FACETS = 512
# Meshes with more triangles than this skip the (slow) convexity check.
HUGE_MESH_TRIANGLES = 50_000
# Huge meshes are hulled through this many of their vertices (then made to contain all).
HULL_SAMPLE = 20_000
# Coordinates (and sizes) beyond this magnitude [m] are refused: they are not physical
# (1e9 m is beyond the Moon's orbit) and would overflow the tolerances derived from the
# scene's size (squares of differences of 1e154 are already infinite).
MAX_COORDINATE = 1e9

_T = TypeVar("_T")


def _as_points(points: Any, name: str) -> np.ndarray:
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"obstacle {name!r}: points are not numbers ({e})") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"obstacle {name!r}: points must be an (n, 3) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ShapeError(f"obstacle {name!r}: non-finite coordinates")
    if p.size and float(np.abs(p).max()) > MAX_COORDINATE:
        raise ShapeError(f"obstacle {name!r}: a coordinate is beyond +-{MAX_COORDINATE:g} m "
                         f"({float(np.abs(p).max()):.3g})")
    return p


def _as_vec3(v: Any, what: str, name: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ShapeError(f"obstacle {name!r}: {what} is not 3 numbers") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ShapeError(f"obstacle {name!r}: {what} must be 3 finite numbers, got {v!r}")
    if float(np.abs(a).max()) > MAX_COORDINATE:
        raise ShapeError(f"obstacle {name!r}: {what} {a.tolist()} is beyond +-{MAX_COORDINATE:g} m")
    return a


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` nearly uniformly spread unit vectors (Fibonacci lattice on the sphere)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


class ConvexPolyhedron:
    """A bounded convex polyhedron with its true facets and edges.

    Attributes (read-only numpy arrays):

    - ``name``: the obstacle's name (used in every error and warning).
    - ``vertices`` (V, 3) float64.
    - ``normals`` (K, 3) unit outward facet normals, ``offsets`` (K,): the interior is
      ``{x : normals @ x < offsets}``; coplanar triangles are merged into one facet.
    - ``edges`` (E, 2) int: vertex-index pairs of the true edges, ``edge_facets`` (E, 2)
      the two facets that meet there.
    - ``triangles`` (T, 3) int: a fan triangulation of the facets, wound outward.
    - ``facet_polygons``: list of K int arrays, each facet's vertices counter-clockwise
      seen from outside.

    Build with the constructors (``from_points``, ``box``, ``from_mesh_file``,
    ``from_trimesh``, ``sphere``, ``cylinder``, ``from_halfspaces``), not ``__init__``.
    What is derived from the arrays is computed once and kept: properties as
    ``functools.cached_property``, results with arguments (a growth) by :meth:`memo`.
    """

    __slots__ = (
        "name",
        "vertices",
        "normals",
        "offsets",
        "edges",
        "edge_facets",
        "triangles",
        "_poly_ptr",
        "_poly_idx",
        "__dict__",
    )

    def __init__(
        self,
        name: str,
        vertices: np.ndarray,
        normals: np.ndarray,
        offsets: np.ndarray,
        edges: np.ndarray,
        edge_facets: np.ndarray,
        triangles: np.ndarray,
        poly_ptr: np.ndarray,
        poly_idx: np.ndarray,
    ) -> None:
        self.name = str(name)
        self.vertices = vertices
        self.normals = normals
        self.offsets = offsets
        self.edges = edges
        self.edge_facets = edge_facets
        self.triangles = triangles
        self._poly_ptr = poly_ptr
        self._poly_idx = poly_idx
        for a in (vertices, normals, offsets, edges, edge_facets, triangles, poly_ptr, poly_idx):
            a.setflags(write=False)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled as its arrays only (what is derived from them is derived again)."""
        return (ConvexPolyhedron, (self.name, self.vertices, self.normals, self.offsets, self.edges,
                                   self.edge_facets, self.triangles, self._poly_ptr, self._poly_idx))

    # ------------------------------------------------------------------ derived data
    def __repr__(self) -> str:
        return (
            f"ConvexPolyhedron({self.name!r}, {len(self.vertices)} vertices, "
            f"{len(self.normals)} facets, {len(self.edges)} edges)"
        )

    @cached_property
    def edge_segments(self) -> np.ndarray:
        """(E, 2, 3) the end points of every true edge."""
        s = self.vertices[self.edges]
        s.setflags(write=False)
        return s

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounding box: ``[min, max]``."""
        b = np.vstack([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        b.setflags(write=False)
        return b

    @cached_property
    def centroid(self) -> np.ndarray:
        """(3,) the centre of mass of the solid (a point strictly inside)."""
        # Volume-weighted centroid of the tetrahedra (c0, triangle) around a vertex mean.
        c0 = self.vertices.mean(axis=0)
        t = self.vertices[self.triangles] - c0
        vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2]))
        tot = vol.sum()
        c = c0 + (vol[:, None] * t.sum(axis=1)).sum(axis=0) / (4.0 * tot) if tot > 0 else c0
        c.setflags(write=False)
        return c

    def memo(self, key: Hashable, make: Callable[[], _T]) -> _T:
        """``make()``, computed once per ``key`` and kept on this (immutable) polyhedron:
        what is derived from its shape with arguments (a growth by a radius, the
        verifier's fcl objects)."""
        store = self.__dict__.setdefault("_memo", {})
        if key not in store:
            store[key] = make()
        return store[key]

    @property
    def volume(self) -> float:
        """The solid's volume."""
        c0 = self.vertices.mean(axis=0)
        t = self.vertices[self.triangles] - c0
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    @property
    def diameter(self) -> float:
        """Length of the bounding-box diagonal: the size that scales tolerances
        (an upper bound of the true diameter, within a factor sqrt(3))."""
        b = self.bounds
        return float(np.linalg.norm(b[1] - b[0]))

    @property
    def facet_polygons(self) -> list[np.ndarray]:
        """Each facet's vertex indices, counter-clockwise seen from outside."""
        p = self._poly_ptr
        return [self._poly_idx[p[k] : p[k + 1]] for k in range(len(p) - 1)]

    # ------------------------------------------------------------------ queries
    def contains(self, points: Any, tol: float = 0.0) -> np.ndarray:
        """Bool array: which points lie strictly inside, by more than ``tol`` from every facet."""
        x = np.asarray(points, dtype=np.float64)
        single = x.ndim == 1
        x = x.reshape(-1, 3)
        inside = np.all(x @ self.normals.T < self.offsets - tol, axis=1)
        return inside[0] if single else inside

    def signed_distance_lower_bound(self, points: Any) -> np.ndarray:
        """``max_k (n_k . x - b_k)``: minus the exact depth inside, a lower bound of the
        distance outside (each facet's half-space contains the solid)."""
        x = np.asarray(points, dtype=np.float64)
        single = x.ndim == 1
        d = (x.reshape(-1, 3) @ self.normals.T - self.offsets).max(axis=1)
        return d[0] if single else d

    def support(self, directions: Any) -> np.ndarray:
        """Support function ``h(m) = max_v m . v`` for each row of ``directions``."""
        m = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        return (m @ self.vertices.T).max(axis=1)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_halfspaces(
        cls, normals: Any, offsets: Any, name: str, interior_point: Any | None = None
    ) -> ConvexPolyhedron:
        """The bounded intersection of ``{x : normals @ x <= offsets}``.

        ``interior_point`` must be strictly inside (default: found by linear programming).
        Redundant half-spaces are dropped; the result's facets are the non-redundant ones.
        """
        n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(offsets, dtype=np.float64).reshape(-1)
        if len(n) != len(b) or len(n) < 4:
            raise ShapeError(f"obstacle {name!r}: need at least 4 half-spaces, got {len(n)}")
        if not (np.all(np.isfinite(n)) and np.all(np.isfinite(b))):
            raise ShapeError(f"obstacle {name!r}: non-finite half-space")
        norm = np.linalg.norm(n, axis=1)
        if np.any(norm < 1e-300):
            raise ShapeError(f"obstacle {name!r}: zero half-space normal")
        n = n / norm[:, None]
        b = b / norm
        if interior_point is None:
            c = _chebyshev_center(n, b, name)
        else:
            c = _as_vec3(interior_point, "interior point", name)
        slack = b - n @ c
        if np.any(slack <= 0):
            raise ShapeError(f"obstacle {name!r}: the interior point is not strictly inside")
        # Work relative to the interior point (better conditioning far from the origin).
        return _build(n, slack, c, name)

    @classmethod
    def from_points(
        cls, points: Any, name: str, max_facets: int | None = None
    ) -> ConvexPolyhedron:
        """The convex hull of ``points`` (n, 3), coplanar triangles merged into facets.

        With ``max_facets``, a hull with more facets is replaced by a CONSERVATIVE
        simplification (it contains the hull): half-spaces ``m . x <= h(m)`` for at most
        ``max_facets`` of the hull's facet normals ``m``, spread over the sphere.
        Raises ShapeError on fewer than 4 points, flat or collinear or non-finite input.
        """
        return _hull(points, name, max_facets)[0]

    @classmethod
    def box(cls, min_corner: Any, max_corner: Any, name: str) -> ConvexPolyhedron:
        """The axis-aligned box ``[min, max]``; ShapeError unless min < max in every axis."""
        lo = _as_vec3(min_corner, "box min", name)
        hi = _as_vec3(max_corner, "box max", name)
        if np.any(hi <= lo):
            ax = "xyz"[int(np.argmax(hi <= lo))]
            raise ShapeError(f"obstacle {name!r}: box min must be < max in every axis (fails in {ax})")
        t = _unit_box()
        # every box is the unit box scaled and moved: same topology, vertices mapped, the
        # offsets of the axis normals following (built once through the general path)
        v = lo + t.vertices * (hi - lo)
        v.setflags(write=False)
        b = np.where(t.normals.sum(axis=1) > 0, t.normals @ hi, t.normals @ lo)
        return ConvexPolyhedron(str(name), v, t.normals, b, t.edges, t.edge_facets, t.triangles, t._poly_ptr,
                                t._poly_idx)

    @classmethod
    def _box_by_halfspaces(cls, lo: np.ndarray, hi: np.ndarray, name: str) -> ConvexPolyhedron:
        """The box through the general half-space construction (the template of :meth:`box`)."""
        eye = np.eye(3)
        n = np.vstack([eye, -eye])
        b = np.concatenate([hi, -lo])
        poly = cls.from_halfspaces(n, b, name, (lo + hi) / 2.0)
        return poly._with_paper_edge_order(lo, hi)

    def _with_paper_edge_order(self, lo: np.ndarray, hi: np.ndarray) -> ConvexPolyhedron:
        """A box with its edges numbered as the paper's section 3 numbers them.

        P1..P8 = (hi,lo,lo), (lo,lo,lo), (lo,hi,lo), (hi,hi,lo), then the same at z = hi;
        e1..e12 = P1P2, P2P3, P3P4, P1P4, P1P5, P2P6, P3P7, P4P8, P5P6, P6P7, P7P8, P5P8
        (the paper prints e11 as P2P7, a face diagonal, which cannot be a box edge; P7P8 is
        the edge missing from its list). So chromosome bit k is the paper's e_k, and
        ``--trace-mga`` prints bit strings comparable with Tables 1-2.
        """
        corners = np.array([[hi[0], lo[1], lo[2]], [lo[0], lo[1], lo[2]], [lo[0], hi[1], lo[2]],
                            [hi[0], hi[1], lo[2]]])
        corners = np.vstack([corners, corners + [0.0, 0.0, hi[2] - lo[2]]])
        vid = [int(np.argmin(np.linalg.norm(self.vertices - c, axis=1))) for c in corners]
        pairs = [(1, 2), (2, 3), (3, 4), (1, 4), (1, 5), (2, 6), (3, 7), (4, 8), (5, 6), (6, 7), (7, 8), (5, 8)]
        lookup = {frozenset(map(int, e)): k for k, e in enumerate(self.edges)}
        try:
            order = [lookup[frozenset((vid[a - 1], vid[b - 1]))] for a, b in pairs]
        except KeyError:                     # not the 8-vertex box expected: keep the hull's order
            return self
        if sorted(order) != list(range(len(self.edges))):
            return self
        edges = np.array([[vid[a - 1], vid[b - 1]] for a, b in pairs], dtype=self.edges.dtype)
        return ConvexPolyhedron(self.name, self.vertices, self.normals, self.offsets, edges,
                                self.edge_facets[order].copy(), self.triangles, self._poly_ptr, self._poly_idx)

    @classmethod
    def sphere(cls, center: Any, radii: Any, name: str, n_directions: int = 32) -> ConvexPolyhedron:
        """A polyhedron CIRCUMSCRIBING the ellipsoid with semi-axes ``radii`` (3,) (a sphere
        if all equal) along x, y, z: ``n_directions`` tangent planes
        ``m . x <= m . c + |diag(radii) m|``, so the true shape lies inside."""
        c = _as_vec3(center, "center", name)
        r = _as_vec3(radii, "radii", name)
        if np.any(r <= 0):
            raise ShapeError(f"obstacle {name!r}: sphere radii must be positive, got {r.tolist()}")
        m = fibonacci_directions(n_directions)
        h = np.linalg.norm(m * r, axis=1)  # support function of the ellipsoid
        return cls.from_halfspaces(m, h + m @ c, name, c)

    @classmethod
    def cylinder(
        cls, center: Any, rotation: Any, radius: float, height: float, name: str, sides: int = 16
    ) -> ConvexPolyhedron:
        """A prism of ``sides`` sides CIRCUMSCRIBING the cylinder of ``radius`` and ``height``
        whose axis is ``rotation[:, 2]`` through ``center`` (ROS marker convention)."""
        c = _as_vec3(center, "center", name)
        R = _as_rotation(rotation, name)
        if not (np.isfinite(radius) and np.isfinite(height) and radius > 0 and height > 0):
            raise ShapeError(f"obstacle {name!r}: cylinder radius and height must be positive")
        if max(radius, height) > MAX_COORDINATE:
            raise ShapeError(f"obstacle {name!r}: cylinder radius or height beyond {MAX_COORDINATE:g} m")
        a = 2.0 * math.pi * np.arange(sides) / sides
        side = np.column_stack([np.cos(a), np.sin(a), np.zeros(sides)])
        n_loc = np.vstack([side, [[0, 0, 1.0], [0, 0, -1.0]]])
        b_loc = np.concatenate([np.full(sides, float(radius)), [height / 2.0, height / 2.0]])
        n = n_loc @ R.T
        return cls.from_halfspaces(n, b_loc + n @ c, name, c)

    @classmethod
    def from_trimesh(
        cls, mesh: Any, name: str, max_facets: int | None = DEFAULT_MAX_FACETS
    ) -> tuple[ConvexPolyhedron, list[str]]:
        """The convex hull of a ``trimesh.Trimesh`` and a list of warnings (:func:`mesh_hull`)."""
        return mesh_hull(mesh, name, max_facets)

    @classmethod
    def from_mesh_file(
        cls,
        path: str | os.PathLike[str],
        name: str,
        scale: Any = (1.0, 1.0, 1.0),
        transform: Any | None = None,
        max_facets: int | None = DEFAULT_MAX_FACETS,
    ) -> tuple[ConvexPolyhedron, list[str]]:
        """The convex hull of a mesh file and a list of warnings (:func:`mesh_file_hull`)."""
        return mesh_file_hull(path, name, scale, transform, max_facets)

    # ------------------------------------------------------------------ transforms
    def _translated(self, t: np.ndarray) -> ConvexPolyhedron:
        return self._moved(self.vertices + t, self.normals.copy(), self.offsets + self.normals @ t)

    def _moved(self, vertices: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> ConvexPolyhedron:
        """The same topology (edges, facets, polygons: copied) with new coordinates."""
        return ConvexPolyhedron(self.name, vertices, normals, offsets, self.edges.copy(), self.edge_facets.copy(),
                                self.triangles.copy(), self._poly_ptr.copy(), self._poly_idx.copy())

    def transformed(self, rotation: Any, translation: Any) -> ConvexPolyhedron:
        """The image ``x -> R x + t`` under a rotation ``R`` (proper, orthonormal) and ``t``."""
        R = _as_rotation(rotation, self.name)
        t = _as_vec3(translation, "translation", self.name)
        n = self.normals @ R.T
        return self._moved(self.vertices @ R.T + t, n, self.offsets + n @ t)

    def renamed(self, name: str) -> ConvexPolyhedron:
        """The same shape under another name."""
        return ConvexPolyhedron(name, self.vertices, self.normals, self.offsets, self.edges, self.edge_facets,
                                self.triangles, self._poly_ptr, self._poly_idx)

    def grown(self, radius: float) -> ConvexPolyhedron:
        """Configuration-space growth by ``radius``, CONSERVATIVE: the result contains the
        Minkowski sum P + B(radius), and is close to it along the edges.

        Each half-space ``m . x <= h_P(m) + radius`` (``h_P`` the support function, ``m`` a
        unit vector) contains P + B(radius); we intersect those for m in: the facet
        normals; at each edge, directions along the arc between its two facet normals
        every at most ``2 * GROWTH_STEP`` radians (the rounded edge as a tangent polygon:
        a sharp edge gets more bevels, a nearly flat one none; a tangent plane every 2 d
        radians overshoots a circle by ``1 / cos(d) - 1``, under 1 % at 7.5 degrees); and
        at each vertex the mean of its facet normals (one bevel of the rounded corner).
        Along every edge the result is within 0.86 % of the radius of the true sum; at the
        corners it overshoots more (a box's: up to 8.5 % of the radius), since covering
        every corner's cap within 1 % takes some 300 planes a piece (a box: 306 facets, 912
        edges, against 74 and 192), which every leg would pay. The legs are made exact
        instead (:mod:`.clearance`: each leg tightened against the true rounded shape).
        ``radius == 0`` returns self.
        """
        r = float(radius)
        if not math.isfinite(r) or r < 0:
            raise ShapeError(f"obstacle {self.name!r}: growth radius must be finite and >= 0, got {radius!r}")
        if r == 0.0:
            return self
        return self.memo(("grown", r), lambda: _grown(self, r))


def _grown(p: ConvexPolyhedron, r: float) -> ConvexPolyhedron:
    """The growth of ``p`` by ``r`` > 0 (see :meth:`ConvexPolyhedron.grown`)."""
    # facet normals summed at each vertex, through the facet polygons: one corner bevel
    vm = np.zeros((len(p.vertices), 3))
    np.add.at(vm, p._poly_idx, p.normals[np.repeat(np.arange(len(p.normals)), np.diff(p._poly_ptr))])
    m = growth_directions(p.normals, p.edge_facets, vm)
    h = p.support(m) + r
    c = p.centroid
    return _build(m, h - m @ c, np.asarray(c), p.name)


#: Largest half-gap [rad] between the tangent planes along an edge's rounded side (see
#: ``ConvexPolyhedron.grown``): 1 / cos(7.5 deg) - 1 = 0.86 % of the radius.
GROWTH_STEP = math.radians(7.5)


def growth_directions(normals: np.ndarray, edge_facets: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """The directions of a growth's tangent planes (``ConvexPolyhedron.grown``): facet
    normals, directions along every edge's arc of normals, and the ``corners`` given."""
    a, b = normals[edge_facets[:, 0]], normals[edge_facets[:, 1]]
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))
    k = np.maximum(1, np.ceil(ang / (2.0 * GROWTH_STEP) - 1e-9).astype(np.int64))
    e = np.repeat(np.arange(len(a)), k - 1)
    t = (np.arange(int((k - 1).sum())) - np.repeat(np.cumsum(k - 1) - (k - 1), k - 1) + 1) / k[e]
    # slerp between the two normals (never antipodal: a convex edge's normals differ by < pi)
    s = np.sin(ang[e])
    w0 = np.sin((1.0 - t) * ang[e]) / s
    w1 = np.sin(t * ang[e]) / s
    arc = w0[:, None] * a[e] + w1[:, None] * b[e]
    m = np.vstack([normals, arc, corners])
    ln = np.linalg.norm(m, axis=1)
    return m[ln > 1e-12] / ln[ln > 1e-12][:, None]


def mesh_hull(mesh: Any, name: str, max_facets: int | None = DEFAULT_MAX_FACETS) -> tuple[ConvexPolyhedron, list[str]]:
    """The convex hull of a ``trimesh.Trimesh`` and a list of warnings.

    A non-convex mesh becomes its convex hull with a warning saying so. A huge mesh
    (more than HUGE_MESH_TRIANGLES triangles) is hulled directly from its distinct
    vertices without the convexity check, with a warning; a hull with more than
    ``max_facets`` facets is replaced by a conservative simplification (warned).
    """
    warnings: list[str] = []
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    if len(v) == 0:
        raise ShapeError(f"obstacle {name!r}: the mesh is empty")
    if not np.all(np.isfinite(v)):
        raise ShapeError(f"obstacle {name!r}: the mesh has non-finite vertices")
    if len(f) > HUGE_MESH_TRIANGLES:
        v = _distinct_rows(v)
        warnings.append(
            f"obstacle {name!r}: mesh has {len(f)} triangles; using the convex hull of its "
            f"{len(v)} distinct vertices directly (convexity not checked)"
        )
    elif len(f) > 0:
        try:
            convex = bool(mesh.is_convex)
        except Exception:  # noqa: BLE001 - trimesh may fail on broken meshes
            convex = False
        if not convex:
            warnings.append(f"obstacle {name!r}: mesh is not convex; using its convex hull")
    sample = HULL_SAMPLE if len(f) > HUGE_MESH_TRIANGLES else None
    poly, k, over = _hull(v, name, max_facets, sample=sample)
    if sample is not None and max_facets is not None and len(v) > sample:
        warnings.append(
            f"obstacle {name!r}: hull simplified: approximated through {sample} of its {len(v)} "
            f"vertices and pushed out to contain all of them, a containing polyhedron of "
            f"{len(poly.normals)} facets (reaches at most {over:.3g} m outside the hull of the sample)"
        )
    elif len(poly.normals) < k:
        warnings.append(
            f"obstacle {name!r}: hull has {k} facets; simplified to a containing "
            f"polyhedron of {len(poly.normals)} facets (reaches at most {over:.3g} m outside the hull)"
        )
    return poly, warnings


def mesh_file_hull(path: str | os.PathLike[str], name: str, scale: Any = (1.0, 1.0, 1.0),
                   transform: Any | None = None,
                   max_facets: int | None = DEFAULT_MAX_FACETS) -> tuple[ConvexPolyhedron, list[str]]:
    """Load any mesh trimesh reads (STL, OBJ, PLY, ...), scale it per axis, apply the
    4x4 homogeneous ``transform`` (after scaling), and return its convex hull and
    warnings (see :func:`mesh_hull`).

    Raises ShapeError naming the file for: a scale that is not 3 finite positive
    numbers, a bad transform, a missing file, a directory, a file larger than
    MAX_MESH_BYTES, an unreadable or empty file, more than MAX_MESH_TRIANGLES
    triangles, or a degenerate hull. The file is read without trimesh's vertex
    merging (slow on big meshes); small meshes are merged afterwards for the
    convexity check, huge ones are deduplicated directly.
    """
    path = os.fspath(path)
    v, faces = read_mesh_file(path, name, scale=scale, transform=transform)
    import trimesh

    try:
        if len(faces) <= HUGE_MESH_TRIANGLES:
            mesh = trimesh.Trimesh(vertices=v, faces=faces, process=True)
        else:  # only vertices and faces are used: skip trimesh's bookkeeping
            mesh = SimpleNamespace(vertices=v, faces=faces)
    except Exception as e:  # noqa: BLE001 - e.g. face indices out of range
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} is malformed ({e})") from None
    try:
        return mesh_hull(mesh, name, max_facets=max_facets)
    except ShapeError as e:
        raise ShapeError(f"{e} (mesh file {path!r})") from None


# ---------------------------------------------------------------------- helpers
def _as_rotation(rotation: Any, name: str) -> np.ndarray:
    try:
        R = np.asarray(rotation, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"obstacle {name!r}: rotation is not a 3x3 matrix") from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ShapeError(f"obstacle {name!r}: rotation must be a finite 3x3 matrix")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0:
        raise ShapeError(f"obstacle {name!r}: rotation must be a proper orthonormal matrix")
    return R


def _distinct_rows(v: np.ndarray) -> np.ndarray:
    """The distinct rows of ``v`` (n, 3) (exact duplicates removed; a byte-level unique,
    several times faster than ``np.unique(axis=0)`` on the 600k rows of a big STL)."""
    c = np.ascontiguousarray(v, dtype=np.float64) + 0.0  # + 0.0 turns -0.0 into 0.0
    _, idx = np.unique(c.view(np.dtype((np.void, 24))).reshape(-1), return_index=True)
    return c[np.sort(idx)]


def _support(m: np.ndarray, pts: np.ndarray, block: int = 2_000_000) -> np.ndarray:
    """``max_p m_i . p`` for each row of ``m``, in blocks of bounded memory."""
    out = np.empty(len(m))
    step = max(1, block // max(1, len(pts)))
    for i in range(0, len(m), step):
        out[i : i + step] = (m[i : i + step] @ pts.T).max(axis=1)
    return out


def _hull(points: Any, name: str, max_facets: int | None,
          sample: int | None = None) -> tuple[ConvexPolyhedron, int, float]:
    """Convex hull of points, optionally simplified; returns (polyhedron, number of merged
    hull facets, overshoot = how far the result reaches outside the exact hull, or an
    upper bound of it).

    With ``sample`` (and ``max_facets``), more than ``sample`` points are hulled through
    an evenly strided subset of ``sample`` points plus the extreme points of 26
    directions: the subset's facet normals are kept (spread to ``max_facets``) and each
    plane is then pushed out to the support of ALL points, so the result still contains
    the exact hull; Qhull on the 200k vertices of a finely tessellated sphere takes
    seconds, on 20k a tenth of that."""
    p = _as_points(points, name)
    if len(p) < 4:
        raise ShapeError(f"obstacle {name!r}: needs at least 4 non-coplanar points, got {len(p)}")
    c0 = p.mean(axis=0)
    q = p - c0
    sv = np.linalg.svd(q, compute_uv=False)
    if sv[0] <= 0 or sv[-1] <= _FLAT_TOL * sv[0]:
        kind = "a single point" if sv[0] <= 0 else ("collinear" if sv[1] <= _FLAT_TOL * sv[0] else "flat")
        raise ShapeError(f"obstacle {name!r}: degenerate shape, the points are {kind}")
    sampled = sample is not None and max_facets is not None and len(q) > sample
    if sampled:
        axes = np.array([[a, b, c] for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)
                         if (a, b, c) != (0, 0, 0)], dtype=np.float64)
        extreme = np.argmax(axes @ q.T, axis=1)
        step = int(math.ceil(len(q) / int(sample)))
        qs = q[np.union1d(np.arange(0, len(q), step), extreme)]
    else:
        qs = q
    try:
        hull = ConvexHull(qs)
    except (QhullError, ValueError) as e:
        raise ShapeError(f"obstacle {name!r}: convex hull failed ({str(e).splitlines()[0]})") from None
    hv = qs[hull.vertices]
    size = float(np.linalg.norm(hv.max(axis=0) - hv.min(axis=0)))
    eq = hull.equations  # (T, 4): n . x + d <= 0 inside
    ln = np.linalg.norm(eq[:, :3], axis=1)
    nrm = eq[:, :3] / ln[:, None]
    off = -eq[:, 3] / ln
    key = np.column_stack([nrm, off / size])
    pairs = np.array(sorted(cKDTree(key).query_pairs(_MERGE_TOL)), dtype=np.int64).reshape(-1, 2)
    labels = _components(len(key), pairs)
    _, labels = np.unique(labels, return_inverse=True)
    k = int(labels.max()) + 1
    # Area-weighted mean normal per merged facet.
    tri = qs[hull.simplices]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    m = np.zeros((k, 3))
    np.add.at(m, labels, nrm * (area2[:, None] + 1e-300))
    m /= np.linalg.norm(m, axis=1)[:, None]
    size_of = np.bincount(labels, minlength=k)
    h = np.full(k, -np.inf)
    np.maximum.at(h, labels, off)
    merged = size_of > 1
    simplified = max_facets is not None and k > max_facets
    if simplified:
        m = _spread_subset(m, np.bincount(labels, weights=area2, minlength=k), int(max_facets))
        h = _support(m, q if sampled else hv)
    elif sampled:
        h = _support(m, q)  # the subset's planes, pushed out to contain every point
    elif np.any(merged):
        # Support function of the averaged normals: each plane touches the hull.
        h[merged] = _support(m[merged], hv)
    centre = hv.mean(axis=0)
    poly = _build(m, h - m @ centre, centre, name)
    over = 0.0
    if simplified or sampled:
        if len(nrm) * len(poly.vertices) <= 50_000_000:
            # max over the new vertices v and the exact hull planes of n . v - b
            pv = np.column_stack([poly.vertices, np.ones(len(poly.vertices))])
            over = float(max(0.0, _support(np.column_stack([nrm, -off]), pv).max()))
        else:
            over = float(cKDTree(hv).query(poly.vertices)[0].max())
    return poly._translated(c0), k, over


def _spread_subset(m: np.ndarray, weight: np.ndarray, k: int) -> np.ndarray:
    """At most ``k`` of the unit vectors ``m``, spread over the sphere: bin them by the
    nearest of ``k`` Fibonacci directions and keep the heaviest of each bin."""
    dirs = fibonacci_directions(k)
    _, bin_ = cKDTree(dirs).query(m)
    order = np.lexsort((-weight, bin_))
    first = np.ones(len(order), dtype=bool)
    first[1:] = bin_[order][1:] != bin_[order][:-1]
    return m[order[first]]


_UNIT_BOX: list[ConvexPolyhedron] = []


def _unit_box() -> ConvexPolyhedron:
    """The box [0, 1]^3 with the paper's edge order, built once (vertex coordinates 0/1)."""
    if not _UNIT_BOX:
        t = ConvexPolyhedron._box_by_halfspaces(np.zeros(3), np.ones(3), "unit_box")
        v = np.round(t.vertices)
        v.setflags(write=False)
        _UNIT_BOX.append(ConvexPolyhedron(t.name, v, np.round(t.normals), t.offsets, t.edges, t.edge_facets,
                                          t.triangles, t._poly_ptr, t._poly_idx))
    return _UNIT_BOX[0]


def _build(n: np.ndarray, slack: np.ndarray, c: np.ndarray, name: str) -> ConvexPolyhedron:
    """The polyhedron ``{x : n @ (x - c) <= slack}`` (n unit rows, slack > 0): see
    :mod:`.halfspaces`."""
    return ConvexPolyhedron(name, *polyhedron_arrays(n, slack, c, name))


def union_bounds(polys: Sequence[ConvexPolyhedron]) -> np.ndarray:
    """(2, 3) bounding box of several polyhedra (zeros if none)."""
    if not polys:
        return np.zeros((2, 3))
    b = np.stack([p.bounds for p in polys])
    return np.vstack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])
