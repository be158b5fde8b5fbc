"""Pure conversions between ROS 2 messages and the planning core's data.

Nothing here talks to the ROS graph or plans: every function maps message
objects (``visualization_msgs``, ``geometry_msgs``, ``nav_msgs``) to numpy arrays and
:class:`~pathcoord_ros.core.world.geometry.ConvexPolyhedron` obstacles or back, so the node
stays a thin adapter and everything here is testable without a running ROS graph. The
one piece of state, :class:`MeshCache` (converted meshes by URI, scale and file stamp),
is owned and passed in by the caller.

Input policy (docs/INTERFACE.md): a bad marker or a bad pose is REJECTED with a
warning that names it (``ns/id`` for markers, the index for goal poses) and the rest of
the message is kept. Functions therefore return ``(result, warnings)``; only a problem
that spoils a whole message (a frame mismatch of a ``PoseArray``) raises
:class:`~pathcoord_ros.core.base.errors.InputError`.

Frame policy: frames are compared as tf2 does, without a leading slash (``"/map"`` is
``"map"``, :func:`normalize_frame`). A marker that adds an obstacle, a ``PoseArray``, a
``PoseStamped`` and the poses of a ``GetPlan`` carry the node's ``frame_id``, or another
frame when the caller passes a ``transform`` (``frame, stamp -> (R, t)``, the node's
tf2 lookup, :mod:`.transforms`), which then takes them into ``frame_id``; an
empty ``frame_id`` is refused with an error naming the message (a default-constructed
pose would otherwise silently become the origin of the node's frame);
``DELETE``/``DELETEALL`` markers act whatever their frame, as in RViz.

Marker ``lifetime`` is kept in :attr:`ObstacleUpdate.lifetime`; the node lets the
obstacle expire that long after it arrived, as RViz does with the marker.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any
from urllib.parse import unquote, urlparse

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ..core.base.errors import InputError, InvalidGoalError, PathcoordError
from ..core.base.params import SPECS
from ..core.world.geometry import DEFAULT_MAX_FACETS, MAX_COORDINATE, ConvexPolyhedron, read_mesh_file
from ..core.world.mesh import MeshPieces, cached_pieces, decompose, mesh_key

ObstacleKey = tuple[str, int]
#: ``transform(frame, stamp) -> (R, t)`` into the node's frame (raises InputError naming the frame).
TransformFn = Callable[[str, Time | None], tuple[np.ndarray, np.ndarray]]

#: Marker types accepted as obstacles.
OBSTACLE_TYPES = {
    Marker.CUBE: "CUBE",
    Marker.SPHERE: "SPHERE",
    Marker.CYLINDER: "CYLINDER",
    Marker.MESH_RESOURCE: "MESH_RESOURCE",
    Marker.TRIANGLE_LIST: "TRIANGLE_LIST",
}
_TYPE_NAMES = {
    Marker.ARROW: "ARROW", Marker.LINE_STRIP: "LINE_STRIP", Marker.LINE_LIST: "LINE_LIST",
    Marker.CUBE_LIST: "CUBE_LIST", Marker.SPHERE_LIST: "SPHERE_LIST", Marker.POINTS: "POINTS",
    Marker.TEXT_VIEW_FACING: "TEXT_VIEW_FACING", Marker.ARROW_STRIP: "ARROW_STRIP",
    **OBSTACLE_TYPES,
}


def marker_name(ns: str, marker_id: int) -> str:
    """The obstacle name of marker ``(ns, id)``: ``"ns/id"`` (used in every message)."""
    return f"{ns}/{int(marker_id)}"


def normalize_frame(frame: str) -> str:
    """A frame name as tf2 compares it: without leading slashes (``"/map"`` -> ``"map"``)."""
    return frame.lstrip("/")


class MarkerWarning(str):
    """A warning text about one marker; ``key`` is its ``(ns, id)`` (so that a caller can
    say it once per marker rather than once per message); ``rejected`` is true when the
    marker was left out (false: accepted with a loader's note)."""

    key: ObstacleKey | None
    rejected: bool

    def __new__(cls, text: str, key: ObstacleKey | None = None, rejected: bool = False) -> MarkerWarning:
        obj = super().__new__(cls, text)
        obj.key = key
        obj.rejected = rejected
        return obj


@dataclass(frozen=True)
class ObstacleUpdate:
    """One change to the node's obstacle set, in message order.

    ``action`` is ``"add"`` (insert or replace ``key`` by ``obstacle``), ``"pending"``
    (``key`` becomes the mesh of ``request``, whose decomposition is still to be made: it
    removes what ``key`` held, and the caller holds the world incomplete until the
    decomposition has ended), ``"delete"``
    (remove ``key``), ``"deleteall"`` (remove every obstacle, or only those of
    namespace ``ns`` when ``ns`` is not empty, as visualization_msgs/Marker says) or
    ``"reject"`` (the marker ``key`` could not be used: ``reason`` says why; it removes
    what ``key`` held, and the caller keeps it as rejected until it is replaced or
    deleted). ``frame_id`` is the frame the obstacle is in (normalised, no leading
    slash: the node's, after a transform); ``lifetime`` the marker's lifetime in
    seconds (0: until DELETE/DELETEALL).
    """

    action: str
    key: ObstacleKey | None = None
    ns: str = ""
    obstacle: ConvexPolyhedron | None = None
    frame_id: str = ""
    lifetime: float = 0.0
    #: all convex pieces of a decomposed obstacle (MESH_RESOURCE, TRIANGLE_LIST), all
    #: named like ``obstacle`` (the first); empty for a single convex obstacle
    pieces: tuple[ConvexPolyhedron, ...] = ()
    #: the original mesh of a decomposed obstacle (core.mesh.MeshPieces), for verification
    mesh: Any = None
    #: why a ``reject`` update's marker was left out
    reason: str = ""
    #: a ``reject`` update's marker when a transform was missing (to try again later)
    marker: Any = None
    #: a ``pending`` update's decomposition (:class:`MeshRequest`)
    request: Any = None

    @property
    def all_pieces(self) -> tuple[ConvexPolyhedron, ...]:
        """Every convex piece of this obstacle (just ``obstacle`` when not decomposed)."""
        if self.pieces:
            return self.pieces
        return () if self.obstacle is None else (self.obstacle,)


# ---------------------------------------------------------------------------- poses
def quaternion_to_matrix(q: Quaternion | Sequence[float], what: str = "orientation") -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion ``(x, y, z, w)``, normalised first.

    Raises InputError on a non-finite or zero quaternion (no rotation to normalise to).
    """
    if isinstance(q, Quaternion):
        v = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    else:
        v = np.asarray(q, dtype=np.float64).reshape(4)
    if not np.all(np.isfinite(v)):
        raise InputError(f"{what}: non-finite quaternion {v.tolist()}")
    big = float(np.abs(v).max())
    if big > 1.0:  # scale down first: the norm of (1e308, 1e308, 0, 0) overflows
        v = v / big
    norm = float(np.linalg.norm(v))
    if norm < 1e-9:
        raise InputError(f"{what}: zero quaternion (no rotation)")
    x, y, z, w = v / norm
    # Standard unit-quaternion rotation matrix.
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_to_transform(pose: Pose, what: str = "pose") -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` of a Pose: rotation (3, 3) and translation (3,); InputError if unusable."""
    t = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise InputError(f"{what}: non-finite position {t.tolist()}")
    return quaternion_to_matrix(pose.orientation, what), t


def check_frame(frame: str, node_frame: str, what: str) -> None:
    """Raise InputError unless ``frame`` is ``node_frame`` (slashes aside); an empty frame
    is refused by name, never taken as the node's."""
    if not frame:
        raise InputError(f"{what} has an empty header.frame_id; set it to the node's frame_id "
                         f"{normalize_frame(node_frame)!r}")
    if normalize_frame(frame) != normalize_frame(node_frame):
        raise InputError(f"{what} is in frame {frame!r}, not the node's frame_id {node_frame!r}")


def _frame_transform(frame: str, node_frame: str, what: str, stamp: Time | None,
                     transform: TransformFn | None) -> tuple[np.ndarray, np.ndarray] | None:
    """None when ``frame`` is the node's; else ``transform``'s ``(R, t)`` for it (without a
    ``transform``: the frame mismatch of :func:`check_frame`)."""
    if not frame or transform is None or normalize_frame(frame) == normalize_frame(node_frame):
        check_frame(frame, node_frame, what)
        return None
    return transform(frame, stamp)


def pose_array_to_goals(msg: PoseArray, frame_id: str, what: str = "the goals message",
                        transform: TransformFn | None = None) -> np.ndarray:
    """Goal points ``(n, 3)`` of a PoseArray, all or nothing, in ``frame_id``.

    A goal list is one unit (INTERFACE.md): if any pose has a non-finite position or one
    beyond +-MAX_COORDINATE (1e9 m), or the message has no frame (or another frame and no
    ``transform``), the whole list is refused with
    :class:`~pathcoord_ros.core.base.errors.InvalidGoalError` naming the first bad pose's index
    (``index``; None for the frame). Planning the other goals would let the caller
    believe every goal is covered. With a ``transform``, a list in another frame is
    transformed at the message's stamp (its error, naming the frame, propagates).
    Orientations are ignored.
    """
    frame = msg.header.frame_id
    if frame and transform is not None and normalize_frame(frame) != normalize_frame(frame_id):
        tf: tuple[np.ndarray, np.ndarray] | None = transform(frame, msg.header.stamp)  # errors name the frame
    else:
        tf = None
        try:
            check_frame(frame, frame_id, what)
        except InputError as e:
            raise InvalidGoalError(f"{e}; the whole goal list is refused") from None
    pts = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses],
                   dtype=np.float64).reshape(-1, 3)
    finite = np.all(np.isfinite(pts), axis=1)
    with np.errstate(invalid="ignore"):
        near = np.all(np.abs(pts) <= MAX_COORDINATE, axis=1)
    bad = np.flatnonzero(~(finite & near))
    if len(bad):
        i = int(bad[0])
        why = (f"non-finite position {pts[i].tolist()}" if not finite[i]
               else f"position {pts[i].tolist()} beyond +-{MAX_COORDINATE:g} m")
        more = f" ({len(bad) - 1} more bad poses)" if len(bad) > 1 else ""
        raise InvalidGoalError(f"goal {i} of {what} has a {why}{more}; the whole goal list of "
                               f"{len(pts)} poses is refused", i)
    return pts if tf is None else pts @ tf[0].T + tf[1]


def pose_stamped_to_point(msg: PoseStamped, frame_id: str, what: str = "start",
                          transform: TransformFn | None = None) -> np.ndarray:
    """The position (3,) of a PoseStamped in ``frame_id``; InputError on a frame mismatch
    (without a ``transform``; with one, its error naming the frame), an empty frame or
    non-finite values."""
    tf = _frame_transform(msg.header.frame_id, frame_id, what, msg.header.stamp, transform)
    p = msg.pose.position
    v = np.array([p.x, p.y, p.z], dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise InputError(f"{what}: non-finite position {v.tolist()}")
    if float(np.abs(v).max()) > MAX_COORDINATE:
        raise InputError(f"{what}: position {v.tolist()} is beyond +-{MAX_COORDINATE:g} m")
    return v if tf is None else tf[0] @ v + tf[1]


# ---------------------------------------------------------------------------- obstacles
def resolve_mesh_uri(uri: str) -> str:
    """File path of a ``file://`` or ``package://pkg/rel/path`` mesh URI (or a plain
    absolute path). ``package://`` is resolved with ament_index_python, as
    resource_retriever does. Raises InputError on anything else."""
    if uri.startswith("/"):
        return uri
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        path = unquote(parsed.netloc + parsed.path)
        if not path:
            raise InputError(f"empty file:// URI {uri!r}")
        return path
    if parsed.scheme == "package":
        pkg, rel = parsed.netloc, unquote(parsed.path).lstrip("/")
        if not pkg:
            raise InputError(f"package:// URI without a package name: {uri!r}")
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            share = get_package_share_directory(pkg)
        except (PackageNotFoundError, OSError, ValueError, LookupError) as e:
            raise InputError(f"cannot resolve {uri!r}: package {pkg!r} not found ({e})") from None
        return os.path.join(share, rel)
    raise InputError(f"unsupported mesh URI {uri!r} (use file:// or package://)")


def _vec3(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


_MESH_PLACEHOLDER = "<mesh>"

#: A mesh's identity for :class:`MeshCache`: its source (file path, mtime_ns and size, or the
#: sha256 of embedded data) and the marker's scale.
MeshKey = tuple[Any, ...]


class MeshCache:
    """Convex hulls of MESH_RESOURCE markers already converted, in the mesh's own frame
    (scaled, not yet posed), keyed by :data:`MeshKey`: a marker re-published with the same
    mesh and scale (only its pose may differ) costs a rigid transform, not a new hull of a
    possibly huge mesh; a file rewritten in place (new mtime or size) is read again.

    Bounded (least recently used entries go first) and safe to share between threads.
    ``hits``/``misses`` count lookups (for logs and tests)."""

    def __init__(self, max_entries: int = 64) -> None:
        self.max_entries = max_entries
        self._entries: OrderedDict[MeshKey, tuple[ConvexPolyhedron, list[str]]] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def lookup(self, key: MeshKey | None) -> Any:
        """The cached entry of ``key`` (None when absent or ``key`` is None)."""
        if key is None:
            return None
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None:
                self._entries.move_to_end(key)
                self.hits += 1
            return hit

    def store(self, key: MeshKey | None, value: Any) -> None:
        """Keep ``value`` under ``key`` (nothing when ``key`` is None)."""
        if key is None:
            return
        with self._lock:
            self.misses += 1
            self._entries[key] = value
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)

    def get_or_load(self, key: MeshKey | None,
                    load: Any) -> tuple[ConvexPolyhedron, list[str]]:
        """The cached ``(hull, warnings)`` of ``key``, else ``load()``'s (then cached; an
        exception is not). ``key`` None: load without caching."""
        if key is not None:
            with self._lock:
                hit = self._entries.get(key)
                if hit is not None:
                    self._entries.move_to_end(key)
                    self.hits += 1
                    return hit[0], list(hit[1])
        poly, warnings = load()
        if key is not None:
            with self._lock:
                self.misses += 1
                self._entries[key] = (poly, list(warnings))
                while len(self._entries) > self.max_entries:
                    self._entries.popitem(last=False)
        return poly, list(warnings)


def _mesh_source_key(m: Marker, scale: np.ndarray) -> MeshKey | None:
    """What identifies a MESH_RESOURCE marker's mesh and scale: the embedded bytes' hash,
    or the resolved file with its mtime and size (None when the file cannot be read)."""
    scale_key = tuple(float(x) for x in scale)
    uri = m.mesh_resource
    if uri.startswith("embedded://"):
        data = bytes(m.mesh_file.data)
        return ("embedded", hashlib.sha256(data).hexdigest(), m.mesh_file.filename, scale_key)
    try:
        path = resolve_mesh_uri(uri)
        st = os.stat(path)
    except (OSError, InputError):
        return None
    return ("file", os.path.realpath(path), st.st_mtime_ns, st.st_size, scale_key)


def _mesh_obstacle(m: Marker, name: str, scale: np.ndarray, R: np.ndarray, t: np.ndarray,
                   cache: MeshCache | None) -> tuple[ConvexPolyhedron, list[str]]:
    """The posed hull of a MESH_RESOURCE marker (through ``cache`` when given). The hull is
    taken in the mesh's frame and then moved: the hull of a rigidly moved mesh is the moved
    hull."""
    uri = m.mesh_resource
    scale_key = tuple(float(x) for x in scale)
    if uri.startswith("embedded://"):
        data = bytes(m.mesh_file.data)
        if not data:
            raise InputError(f"{uri!r} given but mesh_file holds no data")
        suffix = os.path.splitext(m.mesh_file.filename)[1] or ".stl"
        key: MeshKey | None = ("embedded", hashlib.sha256(data).hexdigest(), suffix, scale_key)

        def load() -> tuple[ConvexPolyhedron, list[str]]:
            with tempfile.TemporaryDirectory(prefix="pathcoord_mesh_") as d:
                path = os.path.join(d, "mesh" + suffix)
                with open(path, "wb") as f:
                    f.write(data)
                return ConvexPolyhedron.from_mesh_file(path, _MESH_PLACEHOLDER, scale=scale)
    else:
        if not uri:
            raise InputError("MESH_RESOURCE marker without mesh_resource")
        path = resolve_mesh_uri(uri)
        try:
            st = os.stat(path)
            key = ("file", os.path.realpath(path), st.st_mtime_ns, st.st_size, scale_key)
        except OSError:
            key = None  # missing or unreadable: the loader says why, nothing to cache

        def load() -> tuple[ConvexPolyhedron, list[str]]:
            return ConvexPolyhedron.from_mesh_file(path, _MESH_PLACEHOLDER, scale=scale)

    if cache is None:
        cache = MeshCache(max_entries=0)
    try:
        hull, warnings = cache.get_or_load(key, load)
    except InputError as e:
        raise type(e)(str(e).replace(repr(_MESH_PLACEHOLDER), repr(name))) from None
    return (hull.transformed(R, t).renamed(name),
            [w.replace(repr(_MESH_PLACEHOLDER), repr(name)) for w in warnings])


def _mesh_arrays(m: Marker, name: str, scale: np.ndarray, R: np.ndarray,
                 t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (vertices, faces) of a MESH_RESOURCE marker's mesh, scaled, in the pose."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    uri = m.mesh_resource
    if uri.startswith("embedded://"):
        data = bytes(m.mesh_file.data)
        if not data:
            raise InputError(f"{uri!r} given but mesh_file holds no data")
        suffix = os.path.splitext(m.mesh_file.filename)[1] or ".stl"
        with tempfile.TemporaryDirectory(prefix="pathcoord_mesh_") as d:
            path = os.path.join(d, "mesh" + suffix)
            with open(path, "wb") as f:
                f.write(data)
            return read_mesh_file(path, name, scale=scale, transform=T)
    if not uri:
        raise InputError("MESH_RESOURCE marker without mesh_resource")
    return read_mesh_file(resolve_mesh_uri(uri), name, scale=scale, transform=T)


@dataclass(frozen=True, eq=False)
class MeshRequest:
    """The decomposition of one mesh marker (MESH_RESOURCE or TRIANGLE_LIST), and how its
    pieces become the marker's obstacle: the node runs it in a worker process when neither
    cache holds it (:class:`~.decompositions.MeshJobs`), the obstacles callback never.

    ``vertices``/``faces`` are in the mesh's own frame (scaled, not posed) for a
    MESH_RESOURCE, posed for a TRIANGLE_LIST; the pieces are named by a placeholder until
    :meth:`posed` moves them into the marker's pose and names them ``ns/id``. ``job_key``
    is the work's identity (the mesh's content, the settings and the disk cache), so two
    markers of one mesh share one job; ``memo_key`` keys the pieces in the node's
    :class:`MeshCache` (None: only the disk cache keeps them)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    mode: str
    cache_dir: str | None
    budget: float | None
    R: np.ndarray
    t: np.ndarray
    job_key: str
    memo_key: MeshKey | None = None

    def posed(self, local: MeshPieces) -> MeshPieces:
        """The pieces of the mesh (placeholder-named, mesh frame) as the marker's obstacle."""
        return _posed(local, self.name, self.R, self.t)

    def job(self, job_class: Any) -> Any:
        """The (not yet started) :class:`~..core.world.decomposition.DecompositionJob` of it."""
        return job_class(self.vertices, self.faces, _MESH_PLACEHOLDER, mode=self.mode, cache_dir=self.cache_dir,
                         budget=self.budget)

    def named(self, text: str) -> str:
        """An error or warning of the decomposition with the marker's name in it."""
        text = text.replace(repr(_MESH_PLACEHOLDER), repr(self.name))
        return text if repr(self.name) in text else f"marker {self.name!r}: {text}"


def marker_to_pieces(m: Marker, frame_id: str, mesh_options: Mapping[str, Any] | None = None,
                     mesh_cache: MeshCache | None = None) -> tuple[list[ConvexPolyhedron], list[str], Any]:
    """The convex pieces of one ADD/MODIFY marker, warnings, and (for a decomposed
    MESH_RESOURCE or TRIANGLE_LIST) its :class:`~..core.mesh.MeshPieces`, else None.

    MESH_RESOURCE and TRIANGLE_LIST markers are split by ``mesh.decomposition`` (from
    ``mesh_options``, default ``auto``; ``hull`` gives :func:`marker_to_obstacle`'s
    single hull), here in this thread (the node defers what no cache holds:
    :func:`marker_changes`' ``defer``); every other type is :func:`marker_to_obstacle`.
    All pieces carry the marker's name ``ns/id``. With a ``mesh_cache``, a MESH_RESOURCE
    marker re-published with the same mesh (file stamp), scale and decomposition settings
    is not decomposed again, only moved to its pose."""
    pieces, warnings, mp, _ = _marker_pieces(m, frame_id, mesh_options, mesh_cache, defer=False)
    return pieces, warnings, mp


def _marker_pieces(m: Marker, frame_id: str, mesh_options: Mapping[str, Any] | None, mesh_cache: MeshCache | None,
                   defer: bool) -> tuple[list[ConvexPolyhedron], list[str], Any, MeshRequest | None]:
    """:func:`marker_to_pieces`, or, with ``defer`` and a mesh that neither cache holds,
    ``([], [], None, request)``: the decomposition still to be made."""
    opts = dict(mesh_options or {})
    if m.type not in (Marker.MESH_RESOURCE, Marker.TRIANGLE_LIST) or opts.get("mesh.decomposition", "auto") == "hull":
        poly, w = marker_to_obstacle(m, frame_id, mesh_cache)
        return [poly], w, None, None
    request, local = mesh_request(m, frame_id, opts, mesh_cache)
    if local is None:
        if defer and not one_small_convex_solid(request.vertices, request.faces):
            return [], [], None, request
        try:
            local = decompose(request.vertices, request.faces, _MESH_PLACEHOLDER, mode=request.mode,
                              cache_dir=request.cache_dir, budget=request.budget)
        except InputError as e:
            raise type(e)(request.named(str(e))) from None
        if mesh_cache is not None:
            mesh_cache.store(request.memo_key, local)
    mp = request.posed(local)
    return list(mp.pieces), list(mp.warnings), mp, None


#: A mesh marker of at most this many triangles that is one closed convex solid is
#: decomposed in the obstacles callback (its hull: milliseconds) instead of a worker
#: process, whose start-up (seconds on a loaded machine) would leave the obstacle set
#: pending meanwhile: the soak's 32-triangle cylinder made 2 of 1 000 plans answer
#: STALE_OBSTACLES at load 5-7.
INLINE_MAX_TRIANGLES = 5000


def one_small_convex_solid(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether a mesh is decomposed in the caller's thread by a deferring conversion: at
    most ``INLINE_MAX_TRIANGLES`` triangles forming one closed convex solid (vertices
    merged). Anything else (a CoACD or notch-cutting decomposition, walls) is deferred."""
    if len(faces) > INLINE_MAX_TRIANGLES or len(faces) < 4:
        return False
    try:
        import trimesh

        t = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=True)
        return bool(t.is_watertight and t.body_count == 1 and t.is_convex)
    except Exception:  # noqa: BLE001 - anything odd: the worker decides, with its errors
        return False


def mesh_request(m: Marker, frame_id: str, mesh_options: Mapping[str, Any],
                 mesh_cache: MeshCache | None) -> tuple[MeshRequest, MeshPieces | None]:
    """The :class:`MeshRequest` of a MESH_RESOURCE or TRIANGLE_LIST marker, and its pieces
    (mesh frame, placeholder name) when the node's ``mesh_cache`` or the disk cache holds
    them (milliseconds), else None. Reads the mesh (a file: its parse, a fraction of a
    second for 200k triangles); raises InputError naming the marker."""
    name, scale = _checked_marker(m, frame_id)
    mode = str(mesh_options.get("mesh.decomposition", "auto"))
    cache_dir = mesh_options.get("mesh.cache_dir") or None
    budget = float(mesh_options.get("mesh.decomposition_budget", SPECS["mesh.decomposition_budget"].default))
    try:
        R, t = pose_to_transform(m.pose, f"marker {name!r}: pose")
        memo_key, hit = None, None
        if m.type == Marker.MESH_RESOURCE:
            src = _mesh_source_key(m, scale) if mesh_cache is not None else None
            memo_key = None if src is None else ("pieces", src, mode, cache_dir)
            hit = mesh_cache.lookup(memo_key) if mesh_cache is not None else None
            if hit is not None:  # a re-published or moved marker: no read, no hash
                return MeshRequest(name, hit.vertices, hit.faces, mode, cache_dir, budget or None, R, t, "",
                                   memo_key), hit
            v, f = _mesh_arrays(m, _MESH_PLACEHOLDER, scale, np.eye(3), np.zeros(3))
        else:
            v = _triangle_points(m, name, scale, R, t)
            f, R, t = np.arange(len(v)).reshape(-1, 3), np.eye(3), np.zeros(3)
        # a file's job is known by its stamp and settings (no second hash of a big mesh)
        job_key = repr(memo_key) if memo_key is not None else f"{mesh_key(v, f, mode, DEFAULT_MAX_FACETS)}@{cache_dir}"
        request = MeshRequest(name, v, f, mode, cache_dir, budget or None, R, t, job_key, memo_key)
        hit = cached_pieces(v, f, _MESH_PLACEHOLDER, mode, cache_dir)
        if hit is not None and mesh_cache is not None:
            mesh_cache.store(memo_key, hit)
    except InputError as e:
        msg = str(e).replace(repr(_MESH_PLACEHOLDER), repr(name))
        raise type(e)(msg if repr(name) in msg else f"marker {name!r}: {msg}") from None
    return request, hit


def _posed(local: MeshPieces, name: str, R: np.ndarray, t: np.ndarray) -> MeshPieces:
    """``local`` (mesh frame, placeholder name) moved into the marker's pose and named: the
    pieces of a rigidly moved mesh are the moved pieces, and they still contain it."""
    ph = repr(_MESH_PLACEHOLDER)
    return replace(local, name=name,
                   pieces=tuple(p.transformed(R, t).renamed(name) for p in local.pieces),
                   vertices=np.asarray(local.vertices, float) @ R.T + t,
                   warnings=tuple(w.replace(ph, repr(name)) for w in local.warnings))


def _triangle_points(m: Marker, name: str, scale: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A TRIANGLE_LIST marker's points (3 per triangle), checked, scaled and posed."""
    pts = np.array([[p.x, p.y, p.z] for p in m.points], dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(pts)):
        raise InputError(f"marker {name!r}: non-finite points")
    if len(pts) < 3 or len(pts) % 3:
        raise InputError(f"marker {name!r}: TRIANGLE_LIST needs a multiple of 3 points, got {len(pts)}")
    return (pts * scale) @ R.T + t


def _checked_marker(m: Marker, frame_id: str) -> tuple[str, np.ndarray]:
    """The marker's obstacle name and scale, after the checks every obstacle marker
    passes (an obstacle type, the node's frame, a finite positive scale)."""
    name = marker_name(m.ns, m.id)
    if m.type not in OBSTACLE_TYPES:
        tname = _TYPE_NAMES.get(m.type, str(m.type))
        raise InputError(f"marker {name!r}: type {tname} is not an obstacle type "
                         f"(use {', '.join(OBSTACLE_TYPES.values())})")
    if not m.header.frame_id:
        raise InputError(f"marker {name!r}: empty header.frame_id; set it to the node's frame_id "
                         f"{normalize_frame(frame_id)!r}")
    if normalize_frame(m.header.frame_id) != normalize_frame(frame_id):
        raise InputError(f"marker {name!r}: frame {m.header.frame_id!r} is not the node's "
                         f"frame_id {frame_id!r}")
    scale = _vec3(m.scale)
    if not np.all(np.isfinite(scale)):
        raise InputError(f"marker {name!r}: non-finite scale {scale.tolist()}")
    if np.any(scale <= 0):
        raise InputError(f"marker {name!r}: scale must be positive in x, y and z, got {scale.tolist()}")
    return name, scale


def marker_to_obstacle(m: Marker, frame_id: str,
                       mesh_cache: MeshCache | None = None) -> tuple[ConvexPolyhedron, list[str]]:
    """The obstacle of one ADD/MODIFY marker and the loader's warnings.

    - ``CUBE``: a box of size ``scale`` centred at the pose;
    - ``SPHERE``: the polyhedron circumscribing the ellipsoid of diameters ``scale``;
    - ``CYLINDER``: the prism circumscribing the (elliptic) cylinder of diameters
      ``scale.x``, ``scale.y`` and height ``scale.z`` along the pose's z axis;
    - ``TRIANGLE_LIST``: the convex hull of ``points`` (scaled by ``scale``, in the pose);
    - ``MESH_RESOURCE``: the convex hull of the mesh (``file://``, ``package://`` or
      ``embedded://`` with ``mesh_file``), scaled by ``scale``, in the pose; converted
      once per mesh and scale when a ``mesh_cache`` is given.

    Raises InputError (ShapeError for a degenerate shape) naming the marker.
    """
    name, scale = _checked_marker(m, frame_id)
    try:
        R, t = pose_to_transform(m.pose, f"marker {name!r}: pose")
        warnings: list[str] = []
        if m.type == Marker.CUBE:
            poly = ConvexPolyhedron.box(-scale / 2, scale / 2, name).transformed(R, t)
        elif m.type == Marker.SPHERE:
            poly = ConvexPolyhedron.sphere(np.zeros(3), scale / 2, name).transformed(R, t)
        elif m.type == Marker.CYLINDER:
            if math.isclose(scale[0], scale[1], rel_tol=1e-12):
                poly = ConvexPolyhedron.cylinder(t, R, scale[0] / 2, scale[2], name)
            else:
                # An affine image of a circumscribing prism circumscribes the image of the
                # circle: scale the unit prism's corners by diag(scale), then rotate.
                unit = ConvexPolyhedron.cylinder(np.zeros(3), np.eye(3), 0.5, 1.0, name)
                poly = ConvexPolyhedron.from_points((unit.vertices * scale) @ R.T + t, name)
        elif m.type == Marker.TRIANGLE_LIST:
            poly = ConvexPolyhedron.from_points(_triangle_points(m, name, scale, R, t), name)
        else:  # MESH_RESOURCE
            poly, warnings = _mesh_obstacle(m, name, scale, R, t, mesh_cache)
    except InputError as e:  # ShapeError included: re-raise the same type, naming the marker
        msg = str(e)
        raise type(e)(msg if repr(name) in msg else f"marker {name!r}: {msg}") from None
    return poly, warnings


def marker_lifetime(m: Marker) -> float:
    """The marker's ``lifetime`` in seconds (0: forever, as in RViz)."""
    return max(0.0, float(m.lifetime.sec) + 1e-9 * float(m.lifetime.nanosec))


def matrix_to_quaternion(R: np.ndarray) -> Quaternion:
    """The unit quaternion of a rotation matrix (Shepperd's method: the largest of the four
    squares first, so that no branch divides by a small number)."""
    m = np.asarray(R, dtype=np.float64).reshape(3, 3)
    tr = float(np.trace(m))
    cands = [tr, m[0, 0], m[1, 1], m[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        w = 0.5 * math.sqrt(max(0.0, 1.0 + tr))
        x, y, z = (m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w)
    elif k == 1:
        x = 0.5 * math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2]))
        w, y, z = (m[2, 1] - m[1, 2]) / (4 * x), (m[0, 1] + m[1, 0]) / (4 * x), (m[0, 2] + m[2, 0]) / (4 * x)
    elif k == 2:
        y = 0.5 * math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2]))
        w, x, z = (m[0, 2] - m[2, 0]) / (4 * y), (m[0, 1] + m[1, 0]) / (4 * y), (m[1, 2] + m[2, 1]) / (4 * y)
    else:
        z = 0.5 * math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2]))
        w, x, y = (m[1, 0] - m[0, 1]) / (4 * z), (m[0, 2] + m[2, 0]) / (4 * z), (m[1, 2] + m[2, 1]) / (4 * z)
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def transformed_marker(m: Marker, R: np.ndarray, t: np.ndarray, frame_id: str) -> Marker:
    """A copy of marker ``m`` in ``frame_id``: its pose composed with the transform
    ``(R, t)`` from its own frame (its points, scale and mesh are in the pose, so they
    follow). Raises InputError on a pose that cannot be used."""
    name = marker_name(m.ns, m.id)
    Rm, tm = pose_to_transform(m.pose, f"marker {name!r}: pose")
    out = copy.deepcopy(m)
    out.header.frame_id = frame_id
    p = R @ tm + t
    out.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    out.pose.orientation = matrix_to_quaternion(R @ Rm)
    return out


def message_stamp(msg: MarkerArray) -> Time:
    """The stamp of an obstacles message: the newest ``header.stamp`` among its markers
    (zero when it has none)."""
    best = (0, 0)
    for m in msg.markers:
        best = max(best, (int(m.header.stamp.sec), int(m.header.stamp.nanosec)))
    return Time(sec=best[0], nanosec=best[1])


def stamp_ns(stamp: Time) -> int:
    """A ``builtin_interfaces/Time`` in integer nanoseconds (for comparisons)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _add_change(m: Marker, frame_id: str, mesh_cache: MeshCache | None, mesh_options: Mapping[str, Any] | None,
                transform: TransformFn | None, defer: bool = False) -> tuple[ObstacleUpdate, list[MarkerWarning]]:
    """The update of one ADD/MODIFY marker (``add``, ``pending`` with ``defer``, or
    ``reject`` with the reason) and its warnings. Never raises."""
    name, key = marker_name(m.ns, m.id), (m.ns, int(m.id))
    lifetime = marker_lifetime(m)
    frame = m.header.frame_id
    if transform is not None and frame and normalize_frame(frame) != normalize_frame(frame_id):
        try:
            R, t = transform(frame, None)  # the latest transform: obstacles are world geometry
        except InputError as e:
            text = f"marker {name!r}: {e}; marker rejected"
            return (ObstacleUpdate("reject", key=key, ns=m.ns, lifetime=lifetime, reason=text, marker=m),
                    [MarkerWarning(text, key, rejected=True)])
        try:
            m = transformed_marker(m, R, t, frame_id)
        except InputError as e:
            text = f"{e}; marker rejected"
            return ObstacleUpdate("reject", key=key, ns=m.ns, reason=text), [MarkerWarning(text, key, True)]
    try:
        pieces, w, mp, request = _marker_pieces(m, frame_id, mesh_options, mesh_cache, defer)
    except PathcoordError as e:
        text = f"{e}; marker rejected"
        return (ObstacleUpdate("reject", key=key, ns=m.ns, lifetime=lifetime, reason=text),
                [MarkerWarning(text, key, rejected=True)])
    except Exception as e:  # noqa: BLE001 - a bug must not cost the other markers
        text = (f"marker {name!r}: unexpected error {type(e).__name__}: {e} (a bug; please report); "
                f"marker rejected")
        return (ObstacleUpdate("reject", key=key, ns=m.ns, lifetime=lifetime, reason=text),
                [MarkerWarning(text, key, rejected=True)])
    if request is not None:
        return (ObstacleUpdate("pending", key=key, ns=m.ns, frame_id=normalize_frame(m.header.frame_id),
                               lifetime=lifetime, request=request), [])
    update = ObstacleUpdate("add", key=key, ns=m.ns, obstacle=pieces[0], frame_id=normalize_frame(m.header.frame_id),
                            lifetime=lifetime, pieces=tuple(pieces) if mp is not None else (), mesh=mp)
    return update, [MarkerWarning(x, key) for x in w]


def marker_changes(msg: MarkerArray, frame_id: str, mesh_cache: MeshCache | None = None,
                   mesh_options: Mapping[str, Any] | None = None, transform: TransformFn | None = None,
                   defer: bool = False) -> tuple[list[ObstacleUpdate], list[MarkerWarning]]:
    """Every change a MarkerArray makes, in message order (``add``, ``delete``,
    ``deleteall`` and ``reject`` updates), and the warnings (each a
    :class:`MarkerWarning` that knows its marker's ``(ns, id)`` and whether it was
    rejected).

    Each bad marker (other type or action, wrong frame without a ``transform`` or with
    no transform to be had, non-finite or non-positive scale, zero quaternion,
    degenerate shape, unreadable mesh) becomes a ``reject`` update naming ``ns/id``;
    the others are kept. This function never raises: should converting one marker
    fail in an unexpected way (a bug), that marker is rejected with a warning saying so
    and the rest are still kept. ``mesh_options``: the ``mesh.*`` parameters (see
    :func:`marker_to_pieces`); ``transform``: the node's tf2 lookup for markers in
    another frame (the latest transform; a marker without one keeps itself in its
    ``reject`` update, ``marker``, to be tried again); ``defer``: a mesh marker whose
    pieces neither cache holds becomes a ``pending`` update (its :class:`MeshRequest`)
    instead of being decomposed here.
    """
    updates: list[ObstacleUpdate] = []
    warnings: list[MarkerWarning] = []
    for m in msg.markers:
        key = (m.ns, int(m.id))
        if m.action == Marker.DELETEALL:
            updates.append(ObstacleUpdate("deleteall", ns=m.ns))
        elif m.action == Marker.DELETE:
            updates.append(ObstacleUpdate("delete", key=key, ns=m.ns))
        elif m.action == Marker.ADD:
            update, w = _add_change(m, frame_id, mesh_cache, mesh_options, transform, defer)
            updates.append(update)
            warnings.extend(w)
        else:
            text = f"marker {marker_name(m.ns, m.id)!r}: unknown action {m.action}; marker rejected"
            updates.append(ObstacleUpdate("reject", key=key, ns=m.ns, reason=text))
            warnings.append(MarkerWarning(text, key, rejected=True))
    return updates, warnings


def markers_to_updates(msg: MarkerArray, frame_id: str, mesh_cache: MeshCache | None = None,
                       mesh_options: Mapping[str, Any] | None = None, transform: TransformFn | None = None,
                       rejections: bool = False, defer: bool = False
                       ) -> tuple[list[ObstacleUpdate], list[MarkerWarning]]:
    """The obstacle updates of a MarkerArray (``add``, ``delete``, ``deleteall``; with
    ``rejections`` also a ``reject`` update per rejected marker, as the node keeps them;
    with ``defer`` ``pending`` ones), in message order, and the warnings: :func:`marker_changes`."""
    updates, warnings = marker_changes(msg, frame_id, mesh_cache, mesh_options, transform, defer)
    return (updates if rejections else [u for u in updates if u.action != "reject"]), warnings


def apply_updates(store: Mapping[ObstacleKey, ObstacleUpdate],
                  updates: Iterable[ObstacleUpdate]) -> dict[ObstacleKey, ObstacleUpdate]:
    """A new obstacle store (key -> its ``add`` update) with ``updates`` applied in order.

    DELETE of an unknown key is a no-op, as in RViz; a ``reject`` or a ``pending``
    removes what its key held (the caller sent something else for it).
    """
    out = dict(store)
    for u in updates:
        if u.action == "add":
            assert u.key is not None
            out[u.key] = u
        elif u.action in ("delete", "reject", "pending"):
            out.pop(u.key, None)  # type: ignore[arg-type]
        elif u.action == "deleteall":
            if u.ns:
                out = {k: v for k, v in out.items() if k[0] != u.ns}
            else:
                out = {}
        else:
            raise ValueError(f"unknown update action {u.action!r}")
    return out


def apply_rejections(rejected: Mapping[ObstacleKey, ObstacleUpdate],
                     updates: Iterable[ObstacleUpdate]) -> dict[ObstacleKey, ObstacleUpdate]:
    """The rejected markers (key -> its ``reject`` update) after ``updates``, in order: a
    ``reject`` enters, an ``add`` or ``pending`` of the same key (the marker replaced), its
    ``delete`` or a ``deleteall`` of its namespace (or of all) clears it."""
    return _kept(rejected, updates, "reject")


def apply_pending(pending: Mapping[ObstacleKey, ObstacleUpdate],
                  updates: Iterable[ObstacleUpdate]) -> dict[ObstacleKey, ObstacleUpdate]:
    """The markers whose decomposition is pending (key -> its ``pending`` update) after
    ``updates``, in order: a ``pending`` enters; any other update of its key (replaced,
    rejected, deleted) or a ``deleteall`` of its namespace (or of all) clears it."""
    return _kept(pending, updates, "pending")


def _kept(held: Mapping[ObstacleKey, ObstacleUpdate], updates: Iterable[ObstacleUpdate],
          action: str) -> dict[ObstacleKey, ObstacleUpdate]:
    """The updates of kind ``action`` held by key after ``updates`` (see :func:`apply_rejections`)."""
    out = dict(held)
    for u in updates:
        if u.action == action:
            assert u.key is not None
            out[u.key] = u
        elif u.action == "deleteall":
            out = {k: v for k, v in out.items() if u.ns and k[0] != u.ns}
        elif u.key is not None:
            out.pop(u.key, None)
    return out


# ---------------------------------------------------------------------------- outputs
def direction_quaternions(points: np.ndarray) -> np.ndarray:
    """Orientation ``(x, y, z, w)`` for each point (k, 3) of a polyline: the rotation
    that turns +x onto the direction of the next segment (the last point keeps the
    last segment's), as yaw then pitch, so the body y axis stays horizontal (no roll).

    With ``d`` the unit direction: yaw ``psi = atan2(dy, dx)``, pitch
    ``theta = atan2(-dz, |d_xy|)`` and ``q = q_z(psi) * q_y(theta)``. Zero-length
    segments take the previous orientation, vertical ones the previous yaw.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    k = len(p)
    if k < 2:
        return np.tile([0.0, 0.0, 0.0, 1.0], (k, 1))
    d = np.diff(p, axis=0)
    seg = np.linalg.norm(d, axis=1)
    horiz = np.hypot(d[:, 0], d[:, 1])
    scale = max(float(np.abs(p).max()), 1.0)
    valid = seg > 1e-12 * scale
    yaw = np.where(horiz > 1e-9 * np.maximum(seg, 1e-300), np.arctan2(d[:, 1], d[:, 0]), np.nan)
    yaw[~valid] = np.nan
    pitch = np.where(valid, np.arctan2(-d[:, 2], horiz), np.nan)
    yaw = _fill_nan(yaw, 0.0)
    pitch = _fill_nan(pitch, 0.0)
    yaw = np.append(yaw, yaw[-1])
    pitch = np.append(pitch, pitch[-1])
    cz, sz = np.cos(yaw / 2), np.sin(yaw / 2)
    cy, sy = np.cos(pitch / 2), np.sin(pitch / 2)
    # q_z(psi) * q_y(theta) in Hamilton convention.
    return np.column_stack([-sz * sy, cz * sy, sz * cy, cz * cy])


def _fill_nan(a: np.ndarray, default: float) -> np.ndarray:
    """Forward-fill NaNs, then back-fill the leading ones; all-NaN -> ``default``."""
    a = a.copy()
    good = ~np.isnan(a)
    if not good.any():
        a[:] = default
        return a
    idx = np.where(good, np.arange(len(a)), 0)
    np.maximum.accumulate(idx, out=idx)
    a = a[idx]
    first = int(np.argmax(good))
    a[:first] = a[first]
    return a


def _stamp(stamp: Time | None) -> Time:
    return stamp if stamp is not None else Time()


def points_to_path(points: np.ndarray, frame_id: str, stamp: Time | None = None,
                   final_orientation: Quaternion | None = None) -> Path:
    """A nav_msgs/Path through ``points`` (k, 3), each pose facing along the direction of
    travel (:func:`direction_quaternions`); ``final_orientation`` replaces the last one."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    q = direction_quaternions(p)
    path = Path(header=header)
    for (x, y, z), (qx, qy, qz, qw) in zip(p.tolist(), q.tolist()):
        ps = PoseStamped(header=Header(frame_id=frame_id, stamp=header.stamp))
        ps.pose.position = Point(x=x, y=y, z=z)
        ps.pose.orientation = Quaternion(x=qx, y=qy, z=qz, w=qw)
        path.poses.append(ps)
    if final_orientation is not None and path.poses:
        path.poses[-1].pose.orientation = final_orientation
    return path


def path_to_points(path: Path) -> np.ndarray:
    """The positions (k, 3) of a nav_msgs/Path."""
    return np.array([[ps.pose.position.x, ps.pose.position.y, ps.pose.position.z] for ps in path.poses],
                    dtype=np.float64).reshape(-1, 3)


def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


TOUR_COLOR = _color(0.1, 0.75, 0.2)
GOAL_COLOR = _color(1.0, 0.55, 0.0)
START_COLOR = _color(0.15, 0.35, 1.0)
LABEL_COLOR = _color(1.0, 1.0, 1.0)
OBSTACLE_COLOR = _color(0.55, 0.55, 0.62, 0.65)


def _base_marker(header: Header, ns: str, mid: int, mtype: int, color: ColorRGBA) -> Marker:
    m = Marker(header=header, ns=ns, id=int(mid), type=mtype, action=Marker.ADD, color=color)
    m.pose.orientation.w = 1.0
    m.frame_locked = False
    return m


def delete_all_marker(header: Header, ns: str = "") -> Marker:
    """A DELETEALL marker (of namespace ``ns``; every namespace when empty)."""
    return Marker(header=header, ns=ns, action=Marker.DELETEALL)


def obstacle_to_marker(poly: ConvexPolyhedron, ns: str, mid: int, frame_id: str,
                       stamp: Time | None = None, color: ColorRGBA | None = None) -> Marker:
    """An RViz marker of an obstacle: a ``CUBE`` when it is an axis-aligned box, else its
    triangles as a ``TRIANGLE_LIST`` (identity pose, unit scale). Feeding it back through
    :func:`marker_to_obstacle` gives the same polyhedron."""
    header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    color = color if color is not None else OBSTACLE_COLOR
    v = np.asarray(poly.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    tol = 1e-9 * max(float(np.abs(v).max()), 1.0)
    at_lo, at_hi = np.abs(v - lo) <= tol, np.abs(v - hi) <= tol
    corner = at_hi.astype(int) @ np.array([1, 2, 4])  # which of the 8 box corners
    if (len(v) == 8 and bool((at_lo | at_hi).all()) and bool((hi - lo > tol).all())
            and len(np.unique(corner)) == 8):
        m = _base_marker(header, ns, mid, Marker.CUBE, color)
        c, s = (lo + hi) / 2, hi - lo
        m.pose.position = Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
        m.scale.x, m.scale.y, m.scale.z = (float(x) for x in s)
        return m
    m = _base_marker(header, ns, mid, Marker.TRIANGLE_LIST, color)
    m.scale.x = m.scale.y = m.scale.z = 1.0
    m.points = [Point(x=x, y=y, z=z) for x, y, z in v[np.asarray(poly.triangles)].reshape(-1, 3).tolist()]
    return m


def obstacles_to_marker_array(obstacles: Sequence[ConvexPolyhedron], ns: str, frame_id: str,
                              stamp: Time | None = None, delete_all_first: bool = True) -> MarkerArray:
    """Markers of ``obstacles`` with ids 0..m-1 in namespace ``ns`` (the demo client's
    obstacle message); a DELETEALL of ``ns`` first, so a re-publish replaces the set."""
    arr = MarkerArray()
    if delete_all_first:
        arr.markers.append(Marker(header=Header(frame_id=frame_id, stamp=_stamp(stamp)), ns=ns,
                                  action=Marker.DELETEALL))
    arr.markers.extend(obstacle_to_marker(p, ns, i, frame_id, stamp) for i, p in enumerate(obstacles))
    return arr


def goals_to_pose_array(goals: np.ndarray, frame_id: str, stamp: Time | None = None) -> PoseArray:
    """A PoseArray of goal points (n, 3), identity orientations."""
    msg = PoseArray(header=Header(frame_id=frame_id, stamp=_stamp(stamp)))
    for x, y, z in np.asarray(goals, dtype=np.float64).reshape(-1, 3).tolist():
        pose = Pose()
        pose.position = Point(x=x, y=y, z=z)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def point_to_pose_stamped(p: Sequence[float] | np.ndarray, frame_id: str,
                          stamp: Time | None = None) -> PoseStamped:
    """A PoseStamped at point ``p`` (3,), identity orientation."""
    x, y, z = (float(c) for c in np.asarray(p, dtype=np.float64).reshape(3))
    msg = PoseStamped(header=Header(frame_id=frame_id, stamp=_stamp(stamp)))
    msg.pose.position = Point(x=x, y=y, z=z)
    msg.pose.orientation.w = 1.0
    return msg


def tour_to_markers(tour_path: np.ndarray, goals: np.ndarray, order: Sequence[int],
                    obstacles: Sequence[ConvexPolyhedron], frame_id: str, stamp: Time | None = None,
                    start: np.ndarray | None = None) -> MarkerArray:
    """The RViz view of a tour: a DELETEALL marker first (clears the previous tour), then
    the closed tour as a LINE_STRIP (ns ``tour``), each goal as a SPHERE (ns ``goals``,
    id = goal index) with its visit number 1..n as TEXT_VIEW_FACING (ns ``labels``), the
    start (ns ``start``) if any, and the obstacles as TRIANGLE_LISTs (ns ``obstacles``).
    Sizes scale with the scene's extent so the picture reads at any scale."""
    header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    path = np.asarray(tour_path, dtype=np.float64).reshape(-1, 3)
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    line_w, goal_d, text_h = _view_sizes([path, g] + ([] if start is None else [np.asarray(start, float)]),
                                         obstacles)

    arr = MarkerArray()
    arr.markers.append(Marker(header=header, action=Marker.DELETEALL))
    line = _base_marker(header, "tour", 0, Marker.LINE_STRIP, TOUR_COLOR)
    line.scale.x = line_w
    line.points = [Point(x=x, y=y, z=z) for x, y, z in path.tolist()]
    arr.markers.append(line)
    visit = {int(goal): k + 1 for k, goal in enumerate(order)}
    for i, (x, y, z) in enumerate(g.tolist()):
        s = _base_marker(header, "goals", i, Marker.SPHERE, GOAL_COLOR)
        s.pose.position = Point(x=x, y=y, z=z)
        s.scale.x = s.scale.y = s.scale.z = goal_d
        arr.markers.append(s)
        t = _base_marker(header, "labels", i, Marker.TEXT_VIEW_FACING, LABEL_COLOR)
        t.pose.position = Point(x=x, y=y, z=z + goal_d + 0.5 * text_h)
        t.scale.z = text_h
        t.text = str(visit.get(i, "?"))
        arr.markers.append(t)
    if start is not None:
        x, y, z = (float(c) for c in np.asarray(start, dtype=np.float64).reshape(3))
        s = _base_marker(header, "start", 0, Marker.SPHERE, START_COLOR)
        s.pose.position = Point(x=x, y=y, z=z)
        s.scale.x = s.scale.y = s.scale.z = 1.3 * goal_d
        arr.markers.append(s)
    arr.markers.extend(_obstacle_view(header, obstacles))
    return arr


def _view_sizes(points: Sequence[np.ndarray], obstacles: Sequence[ConvexPolyhedron]) -> tuple[float, float, float]:
    """Line width, goal diameter and text height of an RViz view, scaled with the extent
    of ``points`` and the obstacles, so that the picture reads at any scale."""
    every = [np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in points]
    every += [np.asarray(o.vertices, dtype=np.float64) for o in obstacles]
    allp = np.vstack([a for a in every if len(a)]) if any(len(a) for a in every) else np.zeros((1, 3))
    extent = float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0))) or 1.0
    return 0.004 * extent, 0.015 * extent, 0.025 * extent


def _obstacle_view(header: Header, obstacles: Sequence[ConvexPolyhedron]) -> list[Marker]:
    """The obstacles as TRIANGLE_LISTs (ns ``obstacles``, id = index, text = name)."""
    out = []
    for j, o in enumerate(obstacles):
        m = _base_marker(header, "obstacles", j, Marker.TRIANGLE_LIST, OBSTACLE_COLOR)
        m.scale.x = m.scale.y = m.scale.z = 1.0
        tri = np.asarray(o.vertices, dtype=np.float64)[np.asarray(o.triangles)].reshape(-1, 3)
        m.points = [Point(x=x, y=y, z=z) for x, y, z in tri.tolist()]
        m.text = o.name
        out.append(m)
    return out


#: One colour per robot of a fleet (matplotlib's tab10), repeated beyond ten robots.
ROBOT_COLORS = tuple(_color(r, g, b) for r, g, b in (
    (0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)))


def _sphere(header: Header, ns: str, mid: int, p: Sequence[float], d: float, color: ColorRGBA) -> Marker:
    s = _base_marker(header, ns, mid, Marker.SPHERE, color)
    s.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    s.scale.x = s.scale.y = s.scale.z = d
    return s


def _text(header: Header, ns: str, mid: int, p: Sequence[float], h: float, color: ColorRGBA, text: str) -> Marker:
    t = _base_marker(header, ns, mid, Marker.TEXT_VIEW_FACING, color)
    t.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    t.scale.z = h
    t.text = text
    return t


def fleet_to_markers(tours: Sequence[Any], goals: np.ndarray, obstacles: Sequence[ConvexPolyhedron],
                     frame_id: str, stamp: Time | None = None) -> MarkerArray:
    """The RViz view of a fleet plan (``tours``: the core's RobotTours, in robot order): a
    DELETEALL first (the previous fleet's markers go), then per robot k, in its colour
    (:data:`ROBOT_COLORS`), its tour as a LINE_STRIP (ns ``tours``, id k; none without
    goals), its start as a SPHERE (ns ``starts``) named by a TEXT_VIEW_FACING (ns
    ``robots``); every goal as a SPHERE in its robot's colour (ns ``goals``, id = goal
    index) with its visit number in that robot's tour, 1 = first (ns ``labels``); the
    obstacles as TRIANGLE_LISTs (ns ``obstacles``)."""
    header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    line_w, goal_d, text_h = _view_sizes([g] + [t.path for t in tours], obstacles)
    arr = MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)])
    visit: dict[int, tuple[int, ColorRGBA]] = {}
    for k, t in enumerate(tours):
        color = ROBOT_COLORS[k % len(ROBOT_COLORS)]
        path = np.asarray(t.path, dtype=np.float64).reshape(-1, 3)
        if t.order and len(path) > 1:
            line = _base_marker(header, "tours", k, Marker.LINE_STRIP, color)
            line.scale.x = line_w
            line.points = [Point(x=x, y=y, z=z) for x, y, z in path.tolist()]
            arr.markers.append(line)
        arr.markers.append(_sphere(header, "starts", k, path[0], 1.6 * goal_d, color))
        above = path[0] + np.array([0.0, 0.0, 1.6 * goal_d + 0.5 * text_h])
        arr.markers.append(_text(header, "robots", k, above, text_h, color, str(t.robot)))
        visit.update({int(i): (v + 1, color) for v, i in enumerate(t.order)})
    for i, p in enumerate(g):
        number, color = visit.get(i, (0, GOAL_COLOR))
        arr.markers.append(_sphere(header, "goals", i, p, goal_d, color))
        above = p + np.array([0.0, 0.0, goal_d + 0.5 * text_h])
        arr.markers.append(_text(header, "labels", i, above, text_h, color, str(number or "?")))
    arr.markers.extend(_obstacle_view(header, obstacles))
    return arr
