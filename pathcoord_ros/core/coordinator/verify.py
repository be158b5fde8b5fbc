"""Independent verification of planned paths with python-fcl.

The planner's own collision test (``World.segments_blocked``, half-space clipping
against GROWN obstacles) is checked here by a different method on the ORIGINAL
obstacles: each obstacle becomes an ``fcl.Convex`` (a solid, so a segment wholly inside
is caught too, unlike a triangle BVH), each path segment an ``fcl.Capsule`` of radius 0
(a segment) placed along it, and fcl's GJK distance decides:

- ``clearance == 0``: the path may touch the surface but not enter deeper than ``tol``
  (decided against the obstacle eroded by ``tol``, see ``Verifier``);
- ``clearance = r > 0``: the path must stay at distance >= r - tol from every original
  obstacle (the grown obstacles the planner avoids contain P + B(r), so a correct path
  does); violation depth = r - distance.

Memory: python-fcl leaks about 30 bytes per ``fcl.CollisionObject`` it ever creates (the
node's soak test showed it). So objects are made once and reused: each obstacle's object
is cached on the polyhedron, and a segment is not a new capsule each time but two
capsules of a power-of-two length 2^e (L/2 < 2^e <= L) from a shared pool, moved onto
``[p, p + 2^e d]`` and ``[q - 2^e d, q]``: their union is exactly the segment, so its
distance to an obstacle is the smaller of the two.

fcl's signed distance (EPA) is NOT used: it answers wrongly for degenerate contacts (a
segment along an obstacle edge gets a large bogus penetration) and can even abort the
process (an uncaught C++ ``std::logic_error`` from libccd's EPA). Unsigned GJK distances
are accurate to rounding; the depth of a penetration, for the report only, is measured
exactly from the obstacle's half-spaces (a 2-variable linear programme).
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import fcl
import numpy as np
from numba import njit

from ..base.errors import InputError
from ..world.geometry import ConvexPolyhedron, union_bounds


@dataclass(frozen=True)
class Violation:
    """One segment of one path that comes too close to (or into) one obstacle.

    ``segment`` i is the piece ``points[i] -> points[i + 1]``; ``depth`` is how far it
    goes into the forbidden zone (penetration for clearance 0, ``clearance - distance``
    otherwise); ``distance`` is fcl's signed distance (negative when penetrating)."""

    key: Hashable | None
    segment: int
    obstacle: str
    depth: float
    distance: float
    p: tuple[float, float, float]
    q: tuple[float, float, float]

    def __str__(self) -> str:
        where = f"path {self.key} " if self.key is not None else ""
        return (
            f"{where}segment {self.segment} {list(self.p)} -> {list(self.q)} enters obstacle "
            f"{self.obstacle!r} by {self.depth:.3g} (signed distance {self.distance:.3g})"
        )


@dataclass(frozen=True)
class GoalViolation:
    """A goal inside an obstacle (or closer to it than the clearance)."""

    goal: int
    obstacle: str
    depth: float
    distance: float

    def __str__(self) -> str:
        return f"goal {self.goal} lies inside obstacle {self.obstacle!r} by {self.depth:.3g}"


def _rotation_z_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking the z axis to the unit vector ``d`` (Rodrigues)."""
    c = float(d[2])
    a = np.array([-d[1], d[0], 0.0])  # ez x d
    s = float(np.linalg.norm(a))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    a /= s
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def penetration_depth(poly: ConvexPolyhedron, p: Any, q: Any) -> float:
    """How deep the segment p -> q gets inside ``poly``: ``max_s min_k (b_k - n_k . x(s))``
    over s in [0, 1] (<= 0 if it stays outside), by linear programming in (s, t)."""
    from scipy.optimize import linprog

    p = np.asarray(p, dtype=np.float64)
    d = np.asarray(q, dtype=np.float64) - p
    # maximise t subject to t + s (n_k . d) <= b_k - n_k . p
    A = np.column_stack([poly.normals @ d, np.ones(len(poly.normals))])
    res = linprog([0.0, -1.0], A_ub=A, b_ub=poly.offsets - poly.normals @ p, bounds=[(0, 1), (None, None)])
    if res.status != 0:  # fall back to the end points
        ends = np.vstack([p, p + d])
        return float(np.max(np.min(poly.offsets - ends @ poly.normals.T, axis=1)))
    return float(res.x[1])


def fcl_convex(poly: ConvexPolyhedron) -> fcl.Convex:
    """The polyhedron as a solid fcl.Convex, faces given as its true facet polygons."""
    faces: list[int] = []
    for f in poly.facet_polygons:
        faces.append(len(f))
        faces.extend(int(i) for i in f)
    verts = np.ascontiguousarray(poly.vertices)
    return fcl.Convex(verts, len(poly.normals), np.asarray(faces, dtype=np.int64))


class _SegmentPool:
    """Reusable fcl objects standing for segments (see the module docstring: python-fcl
    leaks memory per CollisionObject). ``lock`` serialises their use across threads."""

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self._capsules: dict[int, tuple[fcl.CollisionObject, fcl.CollisionObject]] = {}
        self._point = fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform())

    def place(self, p: np.ndarray, q: np.ndarray) -> list[fcl.CollisionObject]:
        """Objects whose union is the segment p -> q, moved into place (hold ``lock``)."""
        d = q - p
        length = float(np.linalg.norm(d))
        if not length > 0:
            self._point.setTransform(fcl.Transform(np.asarray(p, dtype=np.float64)))
            return [self._point]
        _, e = math.frexp(length)  # length = m 2^e, m in [0.5, 1): piece 2^(e-1) in (length/2, length]
        piece = math.ldexp(1.0, e - 1)
        pair = self._capsules.get(e)
        if pair is None:
            pair = tuple(fcl.CollisionObject(fcl.Capsule(0.0, piece), fcl.Transform()) for _ in range(2))
            self._capsules[e] = pair  # type: ignore[assignment]
        u = d / length
        R = _rotation_z_to(u)
        half = 0.5 * piece * u
        pair[0].setTransform(fcl.Transform(R, p + half))
        pair[1].setTransform(fcl.Transform(R, q - half))
        return list(pair)


_POOL = _SegmentPool()


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Generalised winding numbers of the points X (m, 3) with respect to the closed
    triangle mesh (about 1 inside, 0 outside; Van Oosterom-Strackee solid angles),
    compiled (:func:`_winding`: a 200k-triangle mesh took 75 ms a point in numpy)."""
    tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)])
    P = np.ascontiguousarray(np.asarray(X, dtype=np.float64).reshape(-1, 3))
    out = np.zeros(len(P))
    _winding(tri, P, out)
    return out


@njit(cache=True)
def _winding(tri, X, out):
    """``out[i]``: the winding number of ``X[i]`` over the triangles ``tri`` (T, 3, 3)."""
    for i in range(X.shape[0]):
        total = 0.0
        for t in range(tri.shape[0]):
            ax, ay, az = tri[t, 0, 0] - X[i, 0], tri[t, 0, 1] - X[i, 1], tri[t, 0, 2] - X[i, 2]
            bx, by, bz = tri[t, 1, 0] - X[i, 0], tri[t, 1, 1] - X[i, 1], tri[t, 1, 2] - X[i, 2]
            cx, cy, cz = tri[t, 2, 0] - X[i, 0], tri[t, 2, 1] - X[i, 1], tri[t, 2, 2] - X[i, 2]
            la = math.sqrt(ax * ax + ay * ay + az * az)
            lb = math.sqrt(bx * bx + by * by + bz * bz)
            lc = math.sqrt(cx * cx + cy * cy + cz * cz)
            num = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
                   + (cx * ax + cy * ay + cz * az) * lb)
            total += math.atan2(num, den)
        out[i] = total / (2.0 * math.pi)


def segment_triangle_params(p: np.ndarray, q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Parameters s in (0, 1) where the segment p -> q crosses the triangles ``tri``
    (T, 3, 3) (Moller-Trumbore; coplanar triangles are skipped), compiled."""
    P = np.ascontiguousarray(np.asarray(p, dtype=np.float64).reshape(3))
    Q = np.ascontiguousarray(np.asarray(q, dtype=np.float64).reshape(3))
    T = np.ascontiguousarray(np.asarray(tri, dtype=np.float64).reshape(-1, 3, 3))
    out = np.empty(len(T))
    return np.sort(out[:_crossings(P, Q, T, out)])


@njit(cache=True)
def _crossings(p, q, tri, out):
    """The crossings' parameters into ``out``; returns how many."""
    dx, dy, dz = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    small = 1e-14 * max(dx * dx + dy * dy + dz * dz, 1e-300)
    k = 0
    for t in range(tri.shape[0]):
        e1x, e1y, e1z = tri[t, 1, 0] - tri[t, 0, 0], tri[t, 1, 1] - tri[t, 0, 1], tri[t, 1, 2] - tri[t, 0, 2]
        e2x, e2y, e2z = tri[t, 2, 0] - tri[t, 0, 0], tri[t, 2, 1] - tri[t, 0, 1], tri[t, 2, 2] - tri[t, 0, 2]
        hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
        a = e1x * hx + e1y * hy + e1z * hz
        if not abs(a) > small:
            continue
        f = 1.0 / a
        sx, sy, sz = p[0] - tri[t, 0, 0], p[1] - tri[t, 0, 1], p[2] - tri[t, 0, 2]
        u = f * (sx * hx + sy * hy + sz * hz)
        qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
        v = f * (qx * dx + qy * dy + qz * dz)
        w = f * (e2x * qx + e2y * qy + e2z * qz)
        if u >= 0 and v >= 0 and u + v <= 1 and w > 0 and w < 1:
            out[k] = w
            k += 1
    return k


class MeshCheck:
    """One ORIGINAL mesh obstacle for verification: an fcl BVH of its triangles.

    - clearance r > tol: a segment violates when fcl's distance from it to the triangles
      is below r - tol, or when it lies wholly inside a closed mesh (winding number);
    - r <= tol (touching allowed): the segment is cut where it crosses triangles; a piece
      whose middle is inside a closed mesh farther than tol from its surface violates;
      for an open surface (walls) any crossing of a triangle violates.
    """

    def __init__(self, name: str, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.name = name
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        import trimesh

        from ..world.mesh import _components

        m = trimesh.Trimesh(self.vertices, self.faces, process=True, validate=False)
        # closed when every component is (solids touching along faces are not one manifold)
        self.closed = all(bool(c.is_watertight) for c in _components(m))
        self.vertices, self.faces = np.asarray(m.vertices), np.asarray(m.faces)
        self.tri = np.ascontiguousarray(self.vertices[self.faces])
        model = fcl.BVHModel()
        model.beginModel(len(self.vertices), len(self.faces))
        model.addSubModel(self.vertices, self.faces)
        model.endModel()
        self.object = fcl.CollisionObject(model, fcl.Transform())
        self.bounds = np.vstack([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        self._point = fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform())

    def _inside(self, X: np.ndarray) -> np.ndarray:
        """Which points are inside the (closed) mesh; an open surface has no inside."""
        if not self.closed:
            return np.zeros(len(X), dtype=bool)
        out = np.zeros(len(X))
        _winding(self.tri, np.ascontiguousarray(np.asarray(X, dtype=np.float64).reshape(-1, 3)), out)
        return out > 0.5

    def _point_distance(self, x: np.ndarray, request: Any) -> float:
        self._point.setTransform(fcl.Transform(np.asarray(x, dtype=np.float64)))
        return float(fcl.distance(self._point, self.object, request, fcl.DistanceResult()))

    def violation(self, p: np.ndarray, q: np.ndarray, obj: list[fcl.CollisionObject], clearance: float,
                  tol: float, request: Any) -> tuple[float, float] | None:
        """(depth, distance) if the segment violates, else None."""
        dist = math.inf
        for o in obj:
            dist = min(dist, float(fcl.distance(o, self.object, request, fcl.DistanceResult())))
        if clearance > tol:
            if dist < clearance - tol:
                return clearance - dist, dist
            if self._inside(((p + q) / 2.0)[None])[0]:
                return clearance + dist, -dist
            return None
        if dist > tol:                        # wholly in or out: the middle says which
            if self._inside(((p + q) / 2.0)[None])[0]:
                return dist, -dist
            return None
        s = segment_triangle_params(p, q, self.tri)
        length = float(np.linalg.norm(q - p))
        if not self.closed:                   # a wall: crossing it away from the path's bends
            s = s[(s * length > tol) & ((1.0 - s) * length > tol)]
            return (tol, 0.0) if len(s) else None
        cuts = np.unique(np.r_[0.0, s, 1.0])
        mids = p + ((cuts[:-1] + cuts[1:]) / 2.0)[:, None] * (q - p)
        for x, inside in zip(mids, self._inside(mids)):
            if inside:
                depth = self._point_distance(x, request)
                if depth > tol:
                    return depth, -depth
        return None


_FCL_OBJECTS: OrderedDict[tuple[str, Hashable], Any] = OrderedDict()
_FCL_LOCK = threading.Lock()
#: How many fcl objects the process keeps for obstacles seen before (least recently used go).
_FCL_MAX = 4096
_MISSING = object()


def _geometry_digest(o: ConvexPolyhedron) -> str:
    """A hash of the geometry fcl sees of ``o``: vertices, face planes (not the name)."""
    h = hashlib.sha1()
    for a in (o.vertices, o.normals, o.offsets):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def clear_fcl_cache() -> None:
    """Forget the fcl objects kept for obstacles seen before (e.g. a benchmark's 'from
    scratch' run, which must not profit from an earlier plan)."""
    with _FCL_LOCK:
        _FCL_OBJECTS.clear()


class Verifier:
    """fcl collision objects for one obstacle set, built once, checked against many paths.

    ``clearance`` is the robot radius (0: touching allowed); ``tol`` defaults to
    1e-6 x the obstacles' bounding-box diagonal, at least 1e-9.

    Two regimes, both decided by fcl's (unsigned) GJK distance:

    - ``clearance > tol``: violation when ``distance(segment, obstacle) < clearance - tol``;
    - otherwise (touching allowed): each obstacle is ERODED by ``tol`` (its facets moved
      inwards) and a violation is any contact with the eroded solid, i.e. entering the
      obstacle deeper than ``tol``. The reported depth is measured from the half-spaces.
    """

    def __init__(
        self, obstacles: Sequence[ConvexPolyhedron], clearance: float = 0.0, tol: float | None = None,
        meshes: Mapping[str, Any] | None = None,
    ) -> None:
        c = float(clearance)
        if not (np.isfinite(c) and c >= 0):
            raise InputError(f"clearance must be finite and >= 0, got {clearance!r}")
        # Obstacles with an original mesh (``meshes``: name -> object with ``vertices`` and
        # ``faces``, e.g. core.mesh.MeshPieces) are checked against that mesh, not their pieces.
        meshes = dict(meshes or {})
        self.meshes = [MeshCheck(k, m.vertices, m.faces) for k, m in meshes.items()]
        b = union_bounds(list(obstacles))
        self.obstacles = [o for o in obstacles if o.name not in meshes]
        self.clearance = c
        if tol is None:
            tol = max(1e-6 * float(np.linalg.norm(b[1] - b[0])), 1e-9)
        if not (np.isfinite(tol) and tol >= 0):
            raise InputError(f"tolerance must be finite and >= 0, got {tol!r}")
        self.tol = float(tol)
        self.erode = self.clearance <= self.tol
        # fcl objects are made when a path first comes near their obstacle (a tour meets few
        # of a large scene's obstacles), then kept (see _cached)
        self._objects_made: list[fcl.CollisionObject | None] = [None] * len(self.obstacles)
        self._eroded_made: list[Any] = [_MISSING] * len(self.obstacles)
        if self.obstacles:
            self._lo = np.stack([o.bounds[0] for o in self.obstacles])
            self._hi = np.stack([o.bounds[1] for o in self.obstacles])
        else:
            self._lo = self._hi = np.zeros((0, 3))
        self._request = fcl.DistanceRequest(enable_signed_distance=False)

    def _object(self, j: int) -> fcl.CollisionObject:
        """The fcl object of obstacle j."""
        obj = self._objects_made[j]
        if obj is None:
            o = self.obstacles[j]
            obj = self._objects_made[j] = self._cached(
                o, "fcl_object", lambda: fcl.CollisionObject(fcl_convex(o), fcl.Transform()))
        return obj

    def _eroded(self, j: int) -> fcl.CollisionObject | None:
        """The fcl object of obstacle j eroded by ``tol`` (None: too thin to be entered)."""
        obj = self._eroded_made[j]
        if obj is _MISSING:
            o = self.obstacles[j]
            obj = self._eroded_made[j] = self._cached(o, ("fcl_eroded", self.tol), lambda: self._eroded_object(o))
        return obj

    @staticmethod
    def _cached(o: ConvexPolyhedron, key: Hashable, make: Any) -> Any:
        """``make()`` once per polyhedron content and key: kept on the (immutable)
        polyhedron, and in a bounded process-wide table keyed by a hash of its geometry,
        so that a plan on obstacles parsed anew (the node's next request, a replan) reuses
        the fcl objects of every obstacle that did not change."""
        return o.memo(key, lambda: Verifier._shared(o, key, make))

    @staticmethod
    def _shared(o: ConvexPolyhedron, key: Hashable, make: Any) -> Any:
        """``make()`` once per polyhedron content and key in the process-wide table."""
        ck = (_geometry_digest(o), key)
        with _FCL_LOCK:
            obj = _FCL_OBJECTS.get(ck, _MISSING)
            if obj is not _MISSING:
                _FCL_OBJECTS.move_to_end(ck)
        if obj is _MISSING:
            obj = make()
            with _FCL_LOCK:
                _FCL_OBJECTS[ck] = obj
                while len(_FCL_OBJECTS) > _FCL_MAX:
                    _FCL_OBJECTS.popitem(last=False)
        return obj

    def _eroded_object(self, o: ConvexPolyhedron) -> fcl.CollisionObject | None:
        """``{x : n . x <= b - tol}`` as an fcl object; None if that is empty (an obstacle
        thinner than 2 tol cannot be entered deeper than tol)."""
        depth = float(np.min(o.offsets - o.normals @ o.centroid))
        if depth <= 2 * self.tol:
            return None
        try:
            e = ConvexPolyhedron.from_halfspaces(o.normals, o.offsets - self.tol, o.name, o.centroid)
        except InputError:
            return None
        return fcl.CollisionObject(fcl_convex(e), fcl.Transform())

    def _distance(self, pieces: list[fcl.CollisionObject], target: fcl.CollisionObject) -> float:
        """fcl's distance from the union of ``pieces`` (a placed segment) to ``target``."""
        out = math.inf
        for obj in pieces:
            res = fcl.DistanceResult()
            out = min(out, float(fcl.distance(obj, target, self._request, res)))
            if out <= 0.0:
                break
        return out

    def _near(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Obstacles whose box is within clearance + tol of the box [lo, hi] (broad phase)."""
        m = self.clearance + self.tol
        return np.flatnonzero(np.all(lo < self._hi + m, axis=1) & np.all(hi > self._lo - m, axis=1))


    def segment_distances(self, p: Any, q: Any) -> dict[int, float]:
        """fcl distances from the segment p -> q to every nearby ORIGINAL obstacle
        (a negative value means they intersect)."""
        p = np.asarray(p, dtype=np.float64)
        q = np.asarray(q, dtype=np.float64)
        near = self._near(np.minimum(p, q), np.maximum(p, q))
        with _POOL.lock:
            obj = _POOL.place(p, q)
            return {int(j): self._distance(obj, self._object(int(j))) for j in near}

    def _check(self, p: np.ndarray, q: np.ndarray, measure: bool = True) -> list[tuple[int, float, float]]:
        """(obstacle index, depth, signed distance) for each obstacle the piece p -> q
        violates; without ``measure`` penetrations are not measured (depth, distance nan)."""
        out: list[tuple[int, float, float]] = []
        near = self._near(np.minimum(p, q), np.maximum(p, q))
        lo, hi = np.minimum(p, q), np.maximum(p, q)
        m = self.clearance + self.tol
        near_m = [k for k, mc in enumerate(self.meshes)
                  if np.all(lo < mc.bounds[1] + m) and np.all(hi > mc.bounds[0] - m)]
        if not len(near) and not near_m:
            return out
        with _POOL.lock:
            obj = _POOL.place(p, q)
            self._check_near(p, q, obj, near, measure, out)
            for k in near_m:
                v = self.meshes[k].violation(p, q, obj, self.clearance, self.tol, self._request)
                if v is not None:
                    out.append((len(self.obstacles) + k, v[0], v[1]))
        return out

    def _name(self, j: int) -> str:
        """The name of obstacle j (convex obstacles first, then the meshes)."""
        return self.obstacles[j].name if j < len(self.obstacles) else self.meshes[j - len(self.obstacles)].name

    def _check_near(self, p: np.ndarray, q: np.ndarray, obj: list[fcl.CollisionObject], near: np.ndarray,
                    measure: bool, out: list[tuple[int, float, float]]) -> None:
        for j in near:
            j = int(j)
            if self.erode:
                target = self._eroded(j)
                if target is None or self._distance(obj, target) > 0.0:
                    continue
                if not measure:
                    out.append((j, np.nan, np.nan))
                    continue
                dist = -penetration_depth(self.obstacles[j], p, q)
                out.append((j, max(self.clearance - dist, self.tol), dist))
            else:
                dist = self._distance(obj, self._object(j))
                if dist <= 0.0:  # intersecting: fcl gives no depth, measure it
                    if not measure:
                        out.append((j, np.nan, np.nan))
                        continue
                    dist = -penetration_depth(self.obstacles[j], p, q)
                if self.clearance - dist > self.tol:
                    out.append((j, self.clearance - dist, dist))

    def verify_path(self, points: Any, key: Hashable | None = None) -> list[Violation]:
        """Violations of the polyline ``points`` (k, 3): every (segment, obstacle) pair
        closer than ``clearance - tol`` (or penetrating deeper than ``tol`` at clearance 0)."""
        x = np.asarray(points, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3 or not np.all(np.isfinite(x)):
            name = "path" if key is None else f"path {key}"
            raise InputError(f"{name} must be an array of finite (k, 3) points")
        out: list[Violation] = []
        for i in range(len(x) - 1):
            for j, depth, dist in self._check(x[i], x[i + 1]):
                p, q = tuple(x[i].tolist()), tuple(x[i + 1].tolist())
                out.append(Violation(key, i, self._name(j), depth, dist, p, q))
        return out

    def verify_paths(self, paths: Mapping[Hashable, Any]) -> list[Violation]:
        """Violations of several paths, each tagged with its key."""
        out: list[Violation] = []
        for k, pts in paths.items():
            out.extend(self.verify_path(pts, key=k))
        return out

    def segments_violate(self, P: Any, Q: Any) -> np.ndarray:
        """(M,) bool: which segments P[i] -> Q[i] violate (for cross-checks)."""
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        Q = np.asarray(Q, dtype=np.float64).reshape(-1, 3)
        return np.array([bool(self._check(P[i], Q[i], measure=False)) for i in range(len(P))], dtype=bool)

    def goals_inside(self, goals: Any) -> list[GoalViolation]:
        """Goals inside an obstacle by more than ``tol`` (or, with clearance r > tol, closer
        than r - tol to one); each goal is reported with the first such obstacle."""
        g = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
        out: list[GoalViolation] = []
        for i, x in enumerate(g):
            hits = self._check(x, x)
            if hits:
                j, depth, dist = hits[0]
                out.append(GoalViolation(i, self._name(j), depth, dist))
        return out


def verify_path(
    points: Any,
    obstacles: Sequence[ConvexPolyhedron],
    clearance: float = 0.0,
    tol: float | None = None,
) -> list[Violation]:
    """Check one polyline against the ORIGINAL (un-grown) obstacles; see ``Verifier``."""
    return Verifier(obstacles, clearance, tol).verify_path(points)


def verify_paths(
    paths: Mapping[Hashable, Any],
    obstacles: Sequence[ConvexPolyhedron],
    clearance: float = 0.0,
    tol: float | None = None,
) -> list[Violation]:
    """Check several polylines (``{key: points}``); the fcl objects are built once."""
    return Verifier(obstacles, clearance, tol).verify_paths(paths)


def goals_inside(
    goals: Any, obstacles: Sequence[ConvexPolyhedron], tol: float | None = None, clearance: float = 0.0
) -> list[GoalViolation]:
    """Goals strictly inside (deeper than ``tol``) an original obstacle, checked with fcl."""
    return Verifier(obstacles, clearance, tol).goals_inside(goals)
