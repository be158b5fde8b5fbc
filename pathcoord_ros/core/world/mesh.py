"""Non-convex meshes as sets of convex pieces (``mesh.decomposition``).

The planner works on convex polyhedra. A mesh obstacle becomes one or more convex
PIECES, all carrying the obstacle's name (so every error, warning and violation names
the obstacle, and the node's ``(ns, id)`` removes all of them at once):

- ``hull``: the convex hull of the whole mesh (the behaviour before decomposition);
- ``components``: each connected component separately; a component whose hull's volume
  is within ``CONVEX_TOL`` of its own is convex and kept exactly (its hull); a flat
  component (a polygon of a surface mesh) becomes a thin wall (:func:`.seams.wall_polyhedron`);
  a non-convex component becomes its hull, with a warning;
- ``auto`` (default): like ``components``, but each non-convex WATERTIGHT component is
  decomposed into convex pieces by CoACD (``coacd``), tuned for planning (coarse: the
  pieces are made conservative and verified anyway); an open, non-flat component is
  split into its planar facets (walls) when each is a convex polygon — a surface mesh —
  and otherwise (a triangle soup) falls back to its hull with a warning naming the
  obstacle.

CONSERVATIVE pieces: CoACD's parts approximate the solid; each mesh triangle is given
to the part that covers it best and that part is replaced by the hull of its own
vertices and those triangles' vertices. Every triangle of the surface then lies in one
piece, so the union of the pieces contains the surface (and the solid bounded by it,
as far as it is reachable from outside).

Decomposition is slow (seconds), so pieces are cached on disk (``mesh.cache_dir``,
default ``platformdirs.user_cache_dir('pathcoord_ros')/meshes``) under the SHA-256 of the
mesh's vertex and face arrays and the settings: a second plan or a restarted node pays
only the hash and the load.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import ShapeError
from .geometry import DEFAULT_MAX_FACETS, HUGE_MESH_TRIANGLES, ConvexPolyhedron
from .seams import wall_polyhedron

DECOMPOSITIONS = ("auto", "components", "hull")
#: A component is convex when its hull's volume exceeds its own by at most this fraction.
CONVEX_TOL = 1e-6
#: A component is flat when its smallest principal extent is below this x its largest.
FLAT_TOL = 1e-7
#: CoACD settings used by ``auto``. Measured on the clean arch of test/data/meshes
#: (176 triangles): concavity 0.05 takes 1.1 s and its parts overfill the arch by 1.5 %,
#: 0.02 takes 1.7 s and overfills by 0.05 %; more search (150 iterations, resolution
#: 2000) is slower for nothing. No preprocessing (the input is a watertight component).
COACD_SETTINGS: dict[str, Any] = {
    "threshold": 0.02,
    "preprocess_mode": "off",
    "resolution": 1000,
    "mcts_nodes": 10,
    "mcts_iterations": 60,
    "mcts_max_depth": 2,
    "merge": True,
    "seed": 0,
}
#: CoACD's run time grows with the triangle count (a 20k-triangle torus: 156 s), so a
#: bigger component is first simplified to this many triangles (quadric decimation,
#: fast-simplification); the pieces are then grown over the ORIGINAL triangles, so they
#: still contain the mesh.
COACD_MAX_FACES = 2000
#: Bumped whenever the pieces a mesh gives would change (invalidates caches).
_CACHE_VERSION = 2
#: Surface meshes with more planar facets than this are treated as a soup (hull).
MAX_WALLS = 4096


@dataclass(frozen=True)
class MeshPieces:
    """The result of decomposing one mesh obstacle.

    ``pieces``: convex polyhedra, all named ``name``; ``vertices``/``faces``: the
    ORIGINAL mesh (for verification against it); ``walls``: how many pieces are thin
    walls of flat polygons; ``cached``: whether the pieces came from the disk cache."""

    name: str
    pieces: tuple[ConvexPolyhedron, ...]
    vertices: np.ndarray
    faces: np.ndarray
    warnings: tuple[str, ...] = ()
    walls: int = 0
    cached: bool = False


def default_cache_dir() -> str:
    """``<user cache dir>/pathcoord_ros/meshes`` (platformdirs; ~/.cache on Linux)."""
    try:
        from platformdirs import user_cache_dir

        base = user_cache_dir("pathcoord_ros", appauthor=False)
    except ImportError:  # pragma: no cover - platformdirs is a runtime dependency
        base = os.path.join(os.path.expanduser("~"), ".cache", "pathcoord_ros")
    return os.path.join(base, "meshes")


def mesh_key(vertices: np.ndarray, faces: np.ndarray, mode: str, max_facets: int | None) -> str:
    """SHA-256 of the mesh's arrays and every setting that changes its pieces."""
    h = hashlib.sha256()
    # through the buffers, without copies (a 200k-triangle mesh: 5 ms instead of 30)
    h.update(memoryview(np.ascontiguousarray(vertices, dtype=np.float64)).cast("B"))
    h.update(memoryview(np.ascontiguousarray(faces, dtype=np.int64)).cast("B"))
    settings = {"v": _CACHE_VERSION, "mode": mode, "max_facets": max_facets, "coacd": COACD_SETTINGS,
                "convex_tol": CONVEX_TOL, "flat_tol": FLAT_TOL, "coacd_max_faces": COACD_MAX_FACES}
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


def decompose(vertices: Any, faces: Any, name: str, mode: str = "auto", cache_dir: str | None = None,
              max_facets: int | None = DEFAULT_MAX_FACETS, use_cache: bool = True) -> MeshPieces:
    """The convex pieces of the mesh ``(vertices (V, 3), faces (F, 3))`` under ``mode``
    (see the module docstring). ``cache_dir`` (default :func:`default_cache_dir`) holds
    the pieces of non-trivial decompositions; ``use_cache=False`` skips it."""
    if mode not in DECOMPOSITIONS:
        raise ShapeError(f"obstacle {name!r}: mesh.decomposition must be one of "
                         f"{', '.join(DECOMPOSITIONS)}; got {mode!r}")
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        raise ShapeError(f"obstacle {name!r}: the mesh is empty")
    path = None
    if mode != "hull" and use_cache:
        # Looked up before the checks below: only checked meshes are ever cached.
        key = mesh_key(v, f, mode, max_facets)
        path = os.path.join(default_cache_dir() if cache_dir is None else cache_dir, key[:2], key + ".pieces")
        got = _load(path, name, v, f)
        if got is not None:
            return got
    if not np.all(np.isfinite(v)):
        raise ShapeError(f"obstacle {name!r}: the mesh has non-finite vertices")
    if f.min() < 0 or f.max() >= len(v):
        raise ShapeError(f"obstacle {name!r}: the mesh's faces index missing vertices")
    if mode == "hull":
        mesh = _trimesh(v, f, process=len(f) <= 50_000)
        poly, w = ConvexPolyhedron.from_trimesh(mesh, name, max_facets=max_facets)
        return MeshPieces(name, (poly,), v, f, tuple(w))
    try:
        pieces, warnings, walls = _decompose(v, f, name, mode, max_facets)
    except ShapeError:
        raise
    except Exception as e:  # noqa: BLE001 - trimesh / CoACD on a hostile mesh: name the obstacle
        why = " ".join(str(e).split()) or type(e).__name__
        raise ShapeError(f"obstacle {name!r}: mesh decomposition failed ({why}); "
                         f"mesh.decomposition: hull takes the hull instead") from None
    out = MeshPieces(name, tuple(pieces), v, f, tuple(warnings), walls)
    if path is not None:
        _save(path, out)
    return out


# ---------------------------------------------------------------------- the work
def _trimesh(v: np.ndarray, f: np.ndarray, process: bool = True) -> Any:
    import trimesh

    return trimesh.Trimesh(vertices=v, faces=f, process=process, validate=False)


def _decompose(v: np.ndarray, f: np.ndarray, name: str, mode: str,
               max_facets: int | None) -> tuple[list[ConvexPolyhedron], list[str], int]:
    comps = _components(_trimesh(v, f))
    pieces: list[ConvexPolyhedron] = []
    warnings: list[str] = []
    walls = 0
    n_nonconvex = 0
    n_line = 0
    for c in comps:
        pts = np.asarray(c.vertices)
        if len(pts) < 3:
            continue
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if sv[0] <= 0 or sv[1] <= FLAT_TOL * sv[0]:
            n_line += 1
            continue                                     # a point or a line: no obstacle
        if len(sv) < 3 or sv[2] <= FLAT_TOL * sv[0]:
            ws = _flat_walls(c, name)
            pieces.extend(ws)
            walls += len(ws)
            continue
        if c.is_watertight and c.is_volume:
            # Locally convex (every edge convex) and closed means convex; otherwise, below
            # HUGE_MESH_TRIANGLES, the hull's volume decides (coplanar noise, tolerances).
            vol = abs(float(c.volume))
            locally = bool(c.is_convex)
            huge = len(c.faces) > HUGE_MESH_TRIANGLES
            hull_vol = float(c.convex_hull.volume) if not (locally or huge) else float("nan")
            if locally or (not huge and hull_vol <= vol * (1.0 + CONVEX_TOL)):
                poly, w = _convex_piece(pts, len(c.faces), name, max_facets)
                pieces.append(poly)
                warnings.extend(w)
                continue
            n_nonconvex += 1
            if mode == "components":
                how = "a concave edge" if huge else f"hull volume {hull_vol:.4g} vs {vol:.4g}"
                warnings.append(f"obstacle {name!r}: a mesh component is not convex ({how}); using its "
                                f"convex hull (mesh.decomposition: auto decomposes it)")
                pieces.append(ConvexPolyhedron.from_points(pts, name, max_facets=max_facets))
            else:
                got, failed = _coacd_pieces(c, name, max_facets)
                if failed:
                    warnings.append(f"obstacle {name!r}: CoACD gave no convex parts for a non-convex "
                                    f"component; using its convex hull")
                pieces.extend(got)
            continue
        # Open (not watertight), not flat: a surface mesh of planar polygons, or a soup.
        ws = _surface_walls(c, name)
        if ws is not None:
            pieces.extend(ws)
            walls += len(ws)
            continue
        warnings.append(f"obstacle {name!r}: a mesh component is not watertight and not made of "
                        f"convex planar polygons; using its convex hull")
        pieces.append(ConvexPolyhedron.from_points(pts, name, max_facets=max_facets))
    if not pieces:
        why = " (its points are collinear)" if n_line else ""
        raise ShapeError(f"obstacle {name!r}: degenerate mesh, no solid or flat component{why}")
    return pieces, warnings, walls


def _convex_piece(pts: np.ndarray, n_faces: int, name: str,
                  max_facets: int | None) -> tuple[ConvexPolyhedron, list[str]]:
    """The hull of a convex component, simplified like ``ConvexPolyhedron.from_trimesh``
    (huge: through a sample, pushed out to contain all; more than ``max_facets``
    facets: a containing polyhedron), with a warning when simplified."""
    from .geometry import HULL_SAMPLE, _hull

    sample = HULL_SAMPLE if n_faces > HUGE_MESH_TRIANGLES else None
    poly, k, over = _hull(pts, name, max_facets, sample=sample)
    if sample is not None and max_facets is not None and len(pts) > sample:
        return poly, [f"obstacle {name!r}: hull simplified: a component of {n_faces} triangles approximated "
                      f"through {sample} of its {len(pts)} vertices and pushed out to contain all of them, "
                      f"{len(poly.normals)} facets (reaches at most {over:.3g} m outside the hull of the sample)"]
    if len(poly.normals) < k:
        return poly, [f"obstacle {name!r}: hull has {k} facets; simplified to a containing polyhedron of "
                      f"{len(poly.normals)} facets (reaches at most {over:.3g} m outside the hull)"]
    return poly, []


def _components(mesh: Any) -> list[Any]:
    """Connected components of a merged mesh: faces joined across MANIFOLD edges (edges
    of exactly two faces), so that solids touching along an edge or at a corner (boxes
    stacked in one file) stay separate components. Two solids sharing a whole face
    triangle for triangle give coincident face pairs of opposite winding: such a face
    joins the one other face that uses one of its edges the other way round (its own
    solid), not its twin. (trimesh's own ``split`` needs networkx.)"""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(mesh.faces)
    if len(f) == 0:
        return []
    nf = len(f)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])        # directed edges
    fid = np.tile(np.arange(nf), 3)
    e = np.sort(d, axis=1)
    _, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    two = cnt[inv] == 2
    o = np.argsort(inv[two], kind="stable")
    pairs = [fid[two][o].reshape(-1, 2)]
    many = np.flatnonzero(cnt[inv] > 2)
    if len(many):
        pairs.append(_pair_around_edges(np.asarray(mesh.vertices), f, d, fid, inv, many))
    pr = np.vstack(pairs)
    g = coo_matrix((np.ones(len(pr)), (pr[:, 0], pr[:, 1])), shape=(nf, nf))
    _, lab = connected_components(g, directed=False)
    out = []
    for c in np.unique(lab):
        sub = f[lab == c]
        used, inv2 = np.unique(sub, return_inverse=True)
        out.append(_trimesh(np.asarray(mesh.vertices)[used], inv2.reshape(-1, 3)))
    return out


def _pair_around_edges(v: np.ndarray, f: np.ndarray, d: np.ndarray, fid: np.ndarray, inv: np.ndarray,
                       many: np.ndarray) -> np.ndarray:
    """Face pairs across NON-manifold edges: the faces around such an edge, sorted by
    angle, bound wedges; consecutive faces are joined where the wedge between them is
    inside a solid (the first face's outward normal points away from it). Coincident
    faces of two solids touching face to face sort with the zero-width (outside) wedge
    between them."""
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = []
    by_edge: dict[int, list[int]] = {}
    for k in many:
        by_edge.setdefault(int(inv[k]), []).append(int(k))
    for ks in by_edge.values():
        p, q = v[d[ks[0], 0]], v[d[ks[0], 1]]
        ax = (q - p) / np.linalg.norm(q - p)
        fs = fid[ks]
        third = np.array([[x for x in f[j] if x not in (d[ks[0], 0], d[ks[0], 1])][0] for j in fs])
        w = v[third] - p
        w -= np.outer(w @ ax, ax)
        ref = w[0] / np.linalg.norm(w[0])
        ang = np.arctan2(np.cross(ref, w) @ ax, w @ ref) % (2 * np.pi)
        t = np.cross(ax, w)
        sgn = np.sign(np.einsum("ij,ij->i", nrm[fs], t))
        order = np.lexsort((-sgn, np.round(ang, 9)))
        m = len(order)
        for i in range(m):
            a_, b_ = order[i], order[(i + 1) % m]
            if sgn[a_] < 0:                    # the wedge after face a_ is inside its solid
                out.append((fs[a_], fs[b_]))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def _flat_walls(c: Any, name: str) -> list[ConvexPolyhedron]:
    """A flat component: one wall if it is a convex polygon (area equal to its hull's),
    else one wall per triangle."""
    ws = _surface_walls(c, name)
    if ws is not None:
        return ws
    tri = np.asarray(c.vertices)[np.asarray(c.faces)]
    return [wall_polyhedron(t, name) for t in tri if _tri_area(t) > 0]


def _tri_area(t: np.ndarray) -> float:
    return 0.5 * float(np.linalg.norm(np.cross(t[1] - t[0], t[2] - t[0])))


def _surface_walls(c: Any, name: str) -> list[ConvexPolyhedron] | None:
    """The planar facets (coplanar adjacent triangles) of an open surface as walls, if
    each is a convex polygon and there are at most MAX_WALLS; else None."""
    from .seams import polygon_plane

    faces = np.asarray(c.faces)
    verts = np.asarray(c.vertices)
    groups: list[np.ndarray] = [np.asarray(g) for g in c.facets]
    used = np.zeros(len(faces), dtype=bool)
    for g in groups:
        used[g] = True
    groups.extend(np.array([i]) for i in np.flatnonzero(~used))
    if len(groups) > MAX_WALLS or len(groups) > max(4, len(faces) // 2):
        return None                  # mostly single triangles: a soup, not a surface of polygons
    areas = np.asarray(c.area_faces)
    out = []
    for g in groups:
        ids = np.unique(faces[g])
        pts = verts[ids]
        area = float(areas[g].sum())
        if area <= 0:
            continue
        try:
            _, _, ring = polygon_plane(pts, name)
        except ShapeError:
            continue
        # ring area (shoelace in 3D)
        ra = 0.5 * float(np.linalg.norm(np.cross(ring, np.roll(ring, -1, axis=0)).sum(axis=0)))
        if ra > area * (1.0 + 1e-6):
            return None
        out.append(wall_polyhedron(pts, name))
    return out or None


def _coacd_pieces(c: Any, name: str, max_facets: int | None) -> tuple[list[ConvexPolyhedron], bool]:
    """CoACD's convex parts of a watertight component, made conservative (see the module
    docstring), and whether CoACD failed (then the component's hull is the one piece)."""
    try:
        import coacd
    except ImportError:  # pragma: no cover - coacd is a runtime dependency
        raise ShapeError(f"obstacle {name!r}: a non-convex mesh needs coacd (pip install coacd), or "
                         f"mesh.decomposition: components or hull") from None
    coacd.set_log_level("error")
    verts = np.asarray(c.vertices, dtype=np.float64)
    faces = np.asarray(c.faces, dtype=np.int64)
    cv, cf = verts, faces
    if len(faces) > COACD_MAX_FACES:
        try:
            s = c.simplify_quadric_decimation(face_count=COACD_MAX_FACES)
            if len(s.faces) >= 4:
                cv, cf = np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)
        except Exception:  # noqa: BLE001 - fast-simplification missing or failing: the full mesh
            pass
    try:
        parts = coacd.run_coacd(coacd.Mesh(cv, cf), **COACD_SETTINGS)
    except Exception:  # noqa: BLE001 - CoACD refuses some inputs: the hull, still conservative
        parts = []
    hulls = []
    for pv, _ in parts:
        pv = np.asarray(pv, dtype=np.float64)
        try:
            hulls.append(ConvexPolyhedron.from_points(pv, name))
        except ShapeError:
            continue
    if not hulls:
        return [ConvexPolyhedron.from_points(verts, name, max_facets=max_facets)], True
    # Each triangle goes to the part whose half-spaces it violates least (its worst
    # vertex), and that part grows to the hull of its points and those triangles'.
    tri = verts[faces]                                     # (F, 3, 3)
    worst = np.empty((len(faces), len(hulls)))
    for k, h in enumerate(hulls):
        worst[:, k] = h.signed_distance_lower_bound(verts)[faces].max(axis=1)   # per vertex, once
    best = np.argmin(worst, axis=1)
    size = float(np.linalg.norm(verts.max(axis=0) - verts.min(axis=0)))
    tol = 1e-9 * size
    out = []
    for k, h in enumerate(hulls):
        mine = (best == k) & (worst[np.arange(len(faces)), k] > tol)
        if mine.any():
            pts = np.vstack([h.vertices, tri[mine].reshape(-1, 3)])
            out.append(ConvexPolyhedron.from_points(pts, name, max_facets=max_facets))
        else:
            out.append(h)
    return out, False


# ---------------------------------------------------------------------- cache
_FIELDS = ("vertices", "normals", "offsets", "edges", "edge_facets", "triangles", "_poly_ptr", "_poly_idx")


def _save(path: str, mp: MeshPieces) -> None:
    """Write the pieces' arrays, concatenated per field with per-piece lengths, as ONE
    raw file (a JSON header, then the bytes; loading needs no geometry and no pickle),
    atomically; the obstacle's name in warnings is stored as a placeholder. A cache that
    cannot be written is skipped silently (the pieces are still returned)."""
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        blobs, fields, off = [], {}, 0
        for k in _FIELDS:
            parts = [np.ascontiguousarray(getattr(p, k)) for p in mp.pieces]
            a = np.concatenate(parts)
            fields[k] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": off,
                         "counts": [len(x) for x in parts]}
            blobs.append(a.tobytes())
            off += a.nbytes
        warn = [w.replace(repr(mp.name), "\x00") for w in mp.warnings]
        head = json.dumps({"warnings": warn, "walls": mp.walls, "n": len(mp.pieces), "fields": fields}).encode()
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(len(head).to_bytes(8, "little"))
            fh.write(head)
            for bl in blobs:
                fh.write(bl)
        os.replace(tmp, path)
    except OSError:
        pass


def _load(path: str, name: str, v: np.ndarray, f: np.ndarray) -> MeshPieces | None:
    """The cached pieces under this obstacle's name, or None if absent or unreadable."""
    if not os.path.isfile(path):
        return None
    try:
        with open(path, "rb") as fh:
            data = fh.read()
        n_head = int.from_bytes(data[:8], "little")
        meta = json.loads(data[8 : 8 + n_head].decode())
        body = memoryview(data)[8 + n_head :]
        split = {}
        for k in _FIELDS:
            d = meta["fields"][k]
            dt = np.dtype(d["dtype"])
            count = int(np.prod(d["shape"]))
            a = np.frombuffer(body, dtype=dt, count=count, offset=int(d["offset"])).reshape(d["shape"])
            split[k] = np.split(a, np.cumsum(d["counts"])[:-1])
        n = int(meta["n"])
        pieces = tuple(ConvexPolyhedron(name, *(np.array(split[k][i]) for k in _FIELDS)) for i in range(n))
    except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError):
        return None
    warn = tuple(w.replace("\x00", repr(name)) for w in meta["warnings"])
    return MeshPieces(name, pieces, v, f, warn, int(meta["walls"]), cached=True)


def pieces_names(pieces: Sequence[ConvexPolyhedron]) -> list[str]:
    """Obstacle names in order of first appearance (pieces of one obstacle share one)."""
    return list(dict.fromkeys(p.name for p in pieces))
