"""Non-convex meshes as sets of convex pieces (``mesh.decomposition``).

The planner works on convex polyhedra. A mesh obstacle becomes one or more convex
PIECES, all carrying the obstacle's name (so every error, warning and violation names
the obstacle, and the node's ``(ns, id)`` removes all of them at once):

- ``hull``: the convex hull of the whole mesh (the behaviour before decomposition);
- ``components``: each connected component separately; a component whose hull's volume
  is within ``CONVEX_TOL`` of its own is convex and kept exactly (its hull); a flat
  component (a polygon of a surface mesh) becomes a thin wall (:func:`.seams.wall_polyhedron`);
  a non-convex component becomes its hull, with a warning;
- ``auto`` (default): like ``components``, but each non-convex closed component is cut
  into convex pieces: exactly at its own notch planes when it has flat faces (a CAD solid,
  :mod:`.notches`), else CoACD's parts clipped to it. A curved open surface with small
  holes (a scan) is read as the solid it bounds; any other open or flat component (a
  building's walls, a triangle soup) becomes thin walls, one per planar facet
  (:mod:`.walls`), never a silent hull.

CONSERVATIVE pieces: the union of the pieces contains the surface. The surface that a
solid's clipped parts miss gets thin walls, so no piece grows over free space (a big CAD
triangle's hull would fill a bay). CoACD's parts of a curved solid (a scan, a torus) miss
its surface a little, everywhere: by the simplification when the solid was simplified
first, by a scan's noise, and by CoACD's rounding. A missed triangle whose corners lie
within ``ABSORB`` x the size beyond the nearest part is taken into that part (the hull of
both; the part grows by at most that along its facet normals); a triangle across two parts
that still reaches beyond them by CoACD's rounding (at most ``COACD_ROUNDING`` x the size)
is covered by pushing every part out along its facet normals by the least distance that
covers them all; only the triangles beyond that get walls (a wall per missed triangle
made a 5k-triangle scan 4 000 walls and a 20k-triangle torus 5 800).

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import PlanCanceled, ShapeError
from ..base.termination import NEVER, Termination
from .geometry import DEFAULT_MAX_FACETS, HUGE_MESH_TRIANGLES, ConvexPolyhedron
from .notches import clipped_parts, exact_pieces
from .walls import plane_walls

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
#: bigger component is first simplified (quadric decimation, fast-simplification) to a
#: tenth of its triangles, within these bounds (:func:`coacd_target_faces`); its parts are
#: clipped to the ORIGINAL solid and the surface they miss gets thin walls, so the pieces
#: still contain the mesh.
COACD_MIN_FACES = 2000
COACD_MAX_FACES = 8000
#: Bumped whenever the pieces a mesh gives would change (invalidates caches).
_CACHE_VERSION = 4
#: A mesh giving more thin walls than this is refused (an error naming the obstacle).
MAX_WALLS = 8192
#: A curved open surface whose holes each have an area below this x its own area is a
#: scan of a solid (its holes are closed). The scan of data/scenes/meshes: 6 holes of
#: 0.015-0.026 % each.
SCAN_HOLE = 0.02
#: A surface triangle is covered by a piece when its corners are within this x the size.
COVER_TOL = 1e-7
#: A triangle of a curved solid that no part covers is taken into the nearest part when its
#: corners lie within this x the size beyond the part's facets (CoACD's own concavity
#: threshold). The scan of data/scenes/meshes, 5114 triangles: 4793 missed by up to 1.5 %
#: of its size (8 cm; the parts come from a simplified mesh), all taken into its 45 parts,
#: which then reach about 1.4 cm beyond the surface, against 4211 walls before. The
#: 20 480-triangle torus of bench/meshes (CoACD on a copy simplified to 2 048): 24 parts
#: and no walls (5 799 pieces before, 5 775 of them walls).
ABSORB = 0.02
#: CoACD's parts miss the surface it was given by its rounding: by up to 2.7e-5 x the size
#: on the 1 024-triangle torus of bench/meshes, so that every triangle across two parts
#: failed the cover test (388 walls). Every part is pushed out by the least distance up to
#: this x the size that covers those triangles (:func:`_pushed_out`).
COACD_ROUNDING = 1e-4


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


#: ``progress(stage, fraction)``: what a decomposition is doing, and how far it is (0..1).
DecompositionProgress = Callable[[str, float], None]


class Watch:
    """A decomposition's own budget and listener: ``check(stage)`` raises a ShapeError
    naming the obstacle once ``stop`` holds (its deadline: ``mesh.decomposition_budget``)
    and PlanCanceled once it is canceled; ``report(stage, fraction)`` tells ``progress``
    and checks."""

    def __init__(self, name: str, stop: Termination = NEVER, budget: float | None = None,
                 progress: DecompositionProgress | None = None) -> None:
        self.name = name
        self.budget = budget if budget else None
        self.stop = stop | Termination.after(self.budget) if self.budget else stop
        self.progress = progress
        self.stage = "starting"

    def check(self, stage: str | None = None) -> None:
        """Raise if the decomposition must stop (see the class docstring)."""
        if stage is not None:
            self.stage = stage
        if self.stop.canceled:
            raise PlanCanceled(f"obstacle {self.name!r}: mesh decomposition canceled while {self.stage}")
        if self.stop.expired:
            raise ShapeError(budget_message(self.name, self.budget, self.stage))

    def report(self, stage: str, fraction: float) -> None:
        """Tell the listener (if any) and check."""
        self.stage = stage
        if self.progress is not None:
            self.progress(stage, float(min(max(fraction, 0.0), 1.0)))
        self.check()


def budget_message(name: str, budget: float | None, stage: str) -> str:
    """The error of a decomposition that ran out of its budget, naming the obstacle."""
    of = f" of {budget:g} s" if budget else ""
    return (f"obstacle {name!r}: mesh decomposition ran out of its time budget{of} while {stage} "
            f"(mesh.decomposition_budget); give it more time, simplify the mesh, or use "
            f"mesh.decomposition: hull")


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
                "convex_tol": CONVEX_TOL, "flat_tol": FLAT_TOL, "coacd_faces": [COACD_MIN_FACES, COACD_MAX_FACES],
                "max_walls": MAX_WALLS, "scan_hole": SCAN_HOLE, "cover_tol": COVER_TOL,
                "absorb": ABSORB, "coacd_rounding": COACD_ROUNDING}
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


def _arrays_of(vertices: Any, faces: Any, name: str, mode: str) -> tuple[np.ndarray, np.ndarray]:
    if mode not in DECOMPOSITIONS:
        raise ShapeError(f"obstacle {name!r}: mesh.decomposition must be one of "
                         f"{', '.join(DECOMPOSITIONS)}; got {mode!r}")
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        raise ShapeError(f"obstacle {name!r}: the mesh is empty")
    return v, f


def _cache_path(v: np.ndarray, f: np.ndarray, mode: str, cache_dir: str | None, max_facets: int | None) -> str:
    key = mesh_key(v, f, mode, max_facets)
    return os.path.join(default_cache_dir() if cache_dir is None else cache_dir, key[:2], key + ".pieces")


def cached_pieces(vertices: Any, faces: Any, name: str, mode: str = "auto", cache_dir: str | None = None,
                  max_facets: int | None = DEFAULT_MAX_FACETS) -> MeshPieces | None:
    """The pieces :func:`decompose` would return, if the disk cache holds them (the hash
    of the mesh and a read: milliseconds), else None; ``hull`` is never cached (it is fast)."""
    v, f = _arrays_of(vertices, faces, name, mode)
    if mode == "hull":
        return None
    return _load(_cache_path(v, f, mode, cache_dir, max_facets), name, v, f)


def decompose(vertices: Any, faces: Any, name: str, mode: str = "auto", cache_dir: str | None = None,
              max_facets: int | None = DEFAULT_MAX_FACETS, use_cache: bool = True, budget: float | None = None,
              stop: Termination = NEVER, progress: DecompositionProgress | None = None) -> MeshPieces:
    """The convex pieces of the mesh ``(vertices (V, 3), faces (F, 3))`` under ``mode``
    (see the module docstring). ``cache_dir`` (default :func:`default_cache_dir`) holds
    the pieces of non-trivial decompositions; ``use_cache=False`` skips it.

    ``budget`` [s] (``mesh.decomposition_budget``; None or 0: none) and ``stop`` end the
    work with a ShapeError naming the obstacle (PlanCanceled when ``stop`` is canceled),
    checked between its steps (components, planes, notch cuts, parts); one CoACD call
    cannot be cut short in this process (:class:`.decomposition.DecompositionJob` runs the
    whole decomposition in a worker process and ends it at its budget). ``progress(stage,
    fraction)`` hears what it does."""
    v, f = _arrays_of(vertices, faces, name, mode)
    path = None
    if mode != "hull" and use_cache:
        # Looked up before the checks below: only checked meshes are ever cached.
        path = _cache_path(v, f, mode, cache_dir, max_facets)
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
    watch = Watch(name, stop, budget, progress)
    try:
        pieces, warnings, walls = _decompose(v, f, name, mode, max_facets, watch)
    except (ShapeError, PlanCanceled):
        raise
    except Exception as e:  # noqa: BLE001 - trimesh / CoACD on a hostile mesh: name the obstacle
        why = " ".join(str(e).split()) or type(e).__name__
        raise ShapeError(f"obstacle {name!r}: mesh decomposition failed ({why}); "
                         f"mesh.decomposition: hull takes the hull instead") from None
    out = MeshPieces(name, tuple(pieces), v, f, tuple(warnings), walls)
    if path is not None:
        _save(path, out)
    watch.report("done", 1.0)
    return out


# ---------------------------------------------------------------------- the work
def _trimesh(v: np.ndarray, f: np.ndarray, process: bool = True) -> Any:
    import trimesh

    return trimesh.Trimesh(vertices=v, faces=f, process=process, validate=False)


def _decompose(v: np.ndarray, f: np.ndarray, name: str, mode: str, max_facets: int | None,
               watch: Watch) -> tuple[list[ConvexPolyhedron], list[str], int]:
    watch.report("cleaning the mesh", 0.0)
    v0 = v
    v, f = _cleaned(v, f)
    if not len(f):
        sv = np.linalg.svd(v0 - v0.mean(axis=0), compute_uv=False)
        why = "its points are collinear" if sv[1] <= FLAT_TOL * max(sv[0], 1e-300) else "every triangle has zero area"
        raise ShapeError(f"obstacle {name!r}: degenerate mesh, no solid or flat component ({why})")
    watch.report("finding its components", 0.02)
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0
    pieces: list[ConvexPolyhedron] = []
    warnings: list[str] = []
    walls = 0
    kinds, comps, n_line = _classified(v, f)
    surface_pts = [np.asarray(c.triangles_center)[:64] for c, k in zip(comps, kinds) if k == "surface"]
    probes = np.vstack(surface_pts) if surface_pts else np.zeros((0, 3))
    total = max(1, sum(len(c.faces) for c in comps))
    done = 0
    for k, (c, kind) in enumerate(zip(comps, kinds)):
        watch.report(f"component {k + 1} of {len(comps)}", 0.05 + 0.9 * done / total)
        done += len(c.faces)
        if kind in ("solid", "scan") and len(probes) and _holds(c, probes):
            kind = "surface"                  # a closed shell with walls inside: a building's envelope
        if kind == "surface":
            ws = plane_walls(_tris(c), name, size, check=watch.check)
        else:
            if kind == "scan":
                c = _trimesh(*_closed_holes(np.asarray(c.vertices), np.asarray(c.faces)), process=False)
                warnings.append(f"obstacle {name!r}: a curved open surface with small holes (a scan) is "
                                f"read as the solid it bounds (its holes closed)")
            got, ws, w = _solid(c, name, mode, max_facets, watch, scan=kind == "scan")
            pieces.extend(got)
            warnings.extend(w)
        pieces.extend(ws)
        walls += len(ws)
    if walls > MAX_WALLS:
        raise ShapeError(f"obstacle {name!r}: the mesh gives {walls} thin walls, more than {MAX_WALLS}; "
                         f"simplify it, or give mesh.decomposition: hull to use its convex hull")
    if not pieces:
        why = " (its points are collinear)" if n_line else ""
        raise ShapeError(f"obstacle {name!r}: degenerate mesh, no solid or flat component{why}")
    return pieces, warnings, walls


def _classified(v: np.ndarray, f: np.ndarray) -> tuple[list[str], list[Any], int]:
    """The mesh's components and what each is: ``surface`` (flat, open, or touching a
    sheet: walls), ``solid`` (closed) or ``scan`` (curved, open only at small holes);
    points and lines are dropped (their count is returned)."""
    kinds: list[str] = []
    comps: list[Any] = []
    n_line = 0
    if not len(f):
        return kinds, comps, n_line
    lab = _component_labels(v, f)
    sheets = _sheet_faces(f)
    for k in np.unique(lab):
        used, local = np.unique(f[lab == k], return_inverse=True)
        c = _trimesh(v[used], local.reshape(-1, 3), process=False)
        pts = np.asarray(c.vertices)
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) if len(pts) >= 3 else np.zeros(1)
        if sv[0] <= 0 or len(sv) < 2 or sv[1] <= FLAT_TOL * sv[0]:
            n_line += 1
            continue                                     # a point or a line: no obstacle
        flat = len(sv) < 3 or sv[2] <= FLAT_TOL * sv[0]
        if flat or sheets[lab == k].any():
            kind = "surface"
        elif c.is_watertight:
            kind = "solid"
        else:
            kind = "scan" if _closable_scan(c) else "surface"
        kinds.append(kind)
        comps.append(c)
    return kinds, comps, n_line


def _holds(c: Any, probes: np.ndarray) -> bool:
    """Does the closed component hold any of the probe points (surface triangles of the
    same mesh) inside (generalised winding number)?"""
    lo, hi = np.asarray(c.bounds)
    sel = probes[np.all((probes > lo) & (probes < hi), axis=1)]
    if not len(sel):
        return False
    tri = np.asarray(c.vertices)[np.asarray(c.faces)]
    for x in sel[:256]:
        a, b, d = (tri[:, k] - x for k in range(3))
        la, lb, ld = (np.linalg.norm(y, axis=1) for y in (a, b, d))
        num = np.einsum("ij,ij->i", a, np.cross(b, d))
        den = (la * lb * ld + np.einsum("ij,ij->i", a, b) * ld + np.einsum("ij,ij->i", b, d) * la
               + np.einsum("ij,ij->i", d, a) * lb)
        if abs(np.arctan2(num, den).sum() / (2.0 * np.pi)) > 0.5:   # generalised winding number
            return True
    return False


def _tris(c: Any) -> np.ndarray:
    return np.asarray(c.vertices)[np.asarray(c.faces)]


def _cleaned(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices merged (exact duplicates), zero-area triangles and repeated triangles
    (same vertices, same winding) dropped: they make NaN angles and false adjacencies."""
    m = _trimesh(v, f, process=True)
    v, f = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    if not len(f):
        return v, f
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    t = v[f]
    a2 = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    f = f[(a2 > (1e-12 * size) ** 2) & (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    # the same triangle twice with the same winding: once (rotations of one cycle are one)
    r = np.argmin(f, axis=1)
    rot = np.stack([np.roll(row, -k) for row, k in zip(f, r)]) if len(f) else f
    _, first = np.unique(rot, axis=0, return_index=True)
    return v, f[np.sort(first)]


def _oriented(c: Any) -> Any:
    """A closed component wound consistently and outward (inside-out boxes are solids)."""
    f = _consistent_winding(np.asarray(c.faces))
    m = _trimesh(np.asarray(c.vertices), f, process=False)
    if float(m.volume) < 0:
        m = _trimesh(np.asarray(c.vertices), f[:, ::-1], process=False)
    return m


def _consistent_winding(f: np.ndarray) -> np.ndarray:
    """Faces flipped so that faces across every manifold edge use it in opposite
    directions (a breadth-first walk from one face per component)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    nf = len(f)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    fid = np.tile(np.arange(nf), 3)
    e = np.sort(d, axis=1)
    _, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    two = np.flatnonzero(cnt[inv] == 2)
    o = two[np.argsort(inv[two], kind="stable")].reshape(-1, 2)
    same = d[o[:, 0], 0] == d[o[:, 1], 0]                # both faces run the edge the same way
    a, b = fid[o[:, 0]], fid[o[:, 1]]
    g = coo_matrix((np.where(same, 2.0, 1.0), (a, b)), shape=(nf, nf)).tocsr()
    g = g + g.T
    flip = np.zeros(nf, dtype=bool)
    _, lab = connected_components(g, directed=False)
    for comp in np.unique(lab):
        seed = int(np.flatnonzero(lab == comp)[0])
        order, pred = breadth_first_order(g, seed, directed=False)
        rest = order[1:]
        same_as_pred = np.asarray(g[pred[rest], rest]).reshape(-1) == 2.0
        for node, p_, sm in zip(rest.tolist(), pred[rest].tolist(), same_as_pred.tolist()):
            flip[node] = flip[p_] ^ sm
    out = f.copy()
    out[flip] = out[flip][:, ::-1]
    return out


def _closable_scan(c: Any) -> bool:
    """An open component that is a curved surface (most triangles alone in their plane)
    with small holes only (each closing less than ``SCAN_HOLE`` x its area): a scan whose
    scanner missed a few spots. Planar surfaces (buildings) never are."""
    from .walls import triangle_planes

    tri = _tris(c)
    size = float(np.linalg.norm(np.ptp(np.asarray(c.vertices), axis=0)))
    lab = triangle_planes(tri, size)[0]
    counts = np.bincount(lab[lab >= 0])
    if np.count_nonzero(counts == 1) < 0.5 * len(tri):
        return False
    loops = _boundary_loops(np.asarray(c.faces))
    if not loops:
        return False
    v = np.asarray(c.vertices)
    area = float(c.area)
    for lp in loops:
        ring = v[lp]
        mid = ring.mean(axis=0)                          # the hole's area: a fan from its middle
        cap = 0.5 * float(np.linalg.norm(np.cross(ring - mid, np.roll(ring, -1, axis=0) - mid), axis=1).sum())
        if cap > SCAN_HOLE * area:
            return False
    return True


def _boundary_loops(f: np.ndarray) -> list[list[int]] | None:
    """The boundary of an open surface as closed vertex loops (following the faces'
    direction), or None if the boundary is not a set of simple loops."""
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(d, axis=1)
    _, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    if np.any(cnt > 2):
        return None
    b = d[cnt[inv.reshape(-1)] == 1]
    nxt: dict[int, int] = {}
    for x, y in b.tolist():
        if x in nxt:
            return None
        nxt[x] = y
    loops, seen = [], set()
    for s0 in nxt:
        if s0 in seen:
            continue
        lp, x = [], s0
        while x not in seen:
            seen.add(x)
            lp.append(x)
            x = nxt.get(x, -1)
            if x < 0:
                return None
        if x != s0:
            return None
        loops.append(lp)
    return loops


def _closed_holes(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The surface with each boundary loop closed by a fan (wound to match)."""
    caps = [[lp[0], lp[i + 1], lp[i]] for lp in (_boundary_loops(f) or []) for i in range(1, len(lp) - 1)]
    return v, np.vstack([f, np.asarray(caps, dtype=np.int64).reshape(-1, 3)])


def _solid(c: Any, name: str, mode: str, max_facets: int | None, watch: Watch,
           scan: bool = False) -> tuple[list[ConvexPolyhedron], list[ConvexPolyhedron], list[str]]:
    """A closed component: (convex pieces, thin walls over the surface they miss, warnings).
    ``scan``: a scan's closed surface (named so in the warnings). Missed triangles near a
    CoACD part are taken into it (:func:`_pushed_out`, :func:`_absorbed`)."""
    c = _oriented(c)
    pts = np.asarray(c.vertices)
    vol = abs(float(c.volume))
    # Locally convex (every edge convex) and closed means convex; otherwise, below
    # HUGE_MESH_TRIANGLES, the hull's volume decides (coplanar noise, tolerances).
    locally = bool(c.is_convex)
    huge = len(c.faces) > HUGE_MESH_TRIANGLES
    hull_vol = float(c.convex_hull.volume) if not (locally or huge) else float("nan")
    if locally or (not huge and hull_vol <= vol * (1.0 + CONVEX_TOL)):
        poly, w = _convex_piece(pts, len(c.faces), name, max_facets)
        return [poly], [], w
    if mode == "components":
        how = "a concave edge" if huge else f"hull volume {hull_vol:.4g} vs {vol:.4g}"
        return ([ConvexPolyhedron.from_points(pts, name, max_facets=max_facets)], [],
                [f"obstacle {name!r}: a mesh component is not convex ({how}); using its "
                 f"convex hull (mesh.decomposition: auto decomposes it)"])
    v, f = pts, np.asarray(c.faces)
    warnings: list[str] = []
    watch.check(f"cutting a solid of {len(f)} triangles at its notch planes")
    parts = exact_pieces(v, f, deadline_check=watch.check)
    curved = parts is None
    if curved:
        watch.check(f"decomposing a curved solid of {len(f)} triangles (CoACD)")
        parts, failed = _coacd_parts(c, name)
        watch.check(f"clipping CoACD's {len(parts)} parts to the solid")
        if failed:
            warnings.append(f"obstacle {name!r}: CoACD gave no convex parts for a non-convex "
                            f"component; using its convex hull")
            return [ConvexPolyhedron.from_points(pts, name, max_facets=max_facets)], [], warnings
        parts = clipped_parts(v, f, parts, check=watch.check)
    pieces = []
    for pv in parts:
        try:
            pieces.append(ConvexPolyhedron.from_points(pv, name, max_facets=max_facets))
        except ShapeError:
            continue                                      # a sliver: the walls below cover it
    if curved and pieces:
        watch.check("taking the missed triangles into the nearest parts")
        pieces, w = _absorbed(v, f, pieces, name, max_facets, "the scan" if scan else "the solid")
        warnings.extend(w)
        watch.check("pushing the parts out by CoACD's rounding")
        pieces = _pushed_out(v, f, pieces, name)
    watch.check("covering the surface the pieces miss with walls")
    return pieces, _uncovered_walls(v, f, pieces, name), warnings


def _absorbed(v: np.ndarray, f: np.ndarray, pieces: list[ConvexPolyhedron], name: str,
              max_facets: int | None, what: str) -> tuple[list[ConvexPolyhedron], list[str]]:
    """A curved solid's pieces with the surface triangles they miss taken in: each triangle
    whose corners lie within ``ABSORB`` x the size beyond the facets of some piece goes to
    the piece it is nearest to (the least such reach), which becomes the hull of its
    vertices and those corners. The new hull lies within the old piece's facets pushed out
    by the reach (a convex set containing both), so a piece grows by at most ``ABSORB`` x
    the size; the triangles beyond it are left to the walls. Returns the pieces and a
    warning (``what``: "the scan" or "the solid") that says how many triangles were taken
    in and the largest reach."""
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    reach = np.full(len(f), np.inf)
    best = np.zeros(len(f), dtype=np.int64)
    for i, p in enumerate(pieces):
        r = p.signed_distance_lower_bound(v)[f].max(axis=1)
        closer = r < reach
        reach[closer] = r[closer]
        best[closer] = i
    take = (reach > COVER_TOL * size) & (reach <= ABSORB * size)
    if not take.any():
        return pieces, []
    out = list(pieces)
    for i in np.unique(best[take]):
        pts = np.vstack([pieces[i].vertices, v[f[take & (best == i)]].reshape(-1, 3)])
        out[i] = ConvexPolyhedron.from_points(pts, name, max_facets=max_facets)
    return out, [f"obstacle {name!r}: {int(take.sum())} triangles of {what} that its convex parts missed "
                 f"(by up to {float(reach[take].max()):.3g} m) were taken into the nearest part"]


def _pushed_out(v: np.ndarray, f: np.ndarray, pieces: list[ConvexPolyhedron],
                name: str) -> list[ConvexPolyhedron]:
    """CoACD's pieces, each pushed out along its facet normals by ``s``: the least distance
    that covers every surface triangle reaching at most ``COACD_ROUNDING`` x the size
    beyond the pieces (:func:`_cover_reach`; pushing every piece by ``s`` lowers every
    point's reach by ``s``). Those are the triangles across two parts, whose corners lie
    in different parts, which taking a triangle into one part (:func:`_absorbed`) does not
    cover. Pushing a convex piece's facets out keeps it convex and within ``s`` of its
    planes; nothing is pushed when every triangle is covered (a piece pushed out has more
    vertices: the scan's 45 pieces had 8 838 instead of 4 810). Triangles farther out are
    left to the walls."""
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    reach = _cover_reach(v, f, pieces)
    near = reach[(reach > COVER_TOL * size) & (reach <= COACD_ROUNDING * size)]
    if not len(near):
        return pieces
    s = float(near.max())
    out = []
    for p in pieces:
        try:
            out.append(ConvexPolyhedron.from_halfspaces(p.normals, p.offsets + s, name,
                                                        interior_point=p.centroid))
        except ShapeError:
            out.append(p)                                  # kept as it is: the walls cover the rest
    return out


def _cover_reach(v: np.ndarray, f: np.ndarray, pieces: list[ConvexPolyhedron]) -> np.ndarray:
    """Per surface triangle, how far it reaches beyond the pieces (0 where covered): a
    triangle is covered when one piece contains its three corners (within ``COVER_TOL`` x
    the size); a triangle spanning several pieces reaches as far as the farthest of a grid
    of 45 points on it lies beyond its nearest piece (``signed_distance_lower_bound``)."""
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    tol = COVER_TOL * size
    reach = np.full(len(f), np.inf)
    covered = np.zeros(len(f), dtype=bool)
    for p in pieces:
        covered |= (p.signed_distance_lower_bound(v) <= tol)[f].all(axis=1)
    reach[covered] = 0.0
    rest = np.flatnonzero(~covered)
    if len(rest) and pieces:
        i, j = np.meshgrid(np.arange(9), np.arange(9), indexing="ij")
        keep = i + j <= 8
        bary = np.column_stack([i[keep], j[keep], 8 - i[keep] - j[keep]]) / 8.0     # (45, 3)
        pts = np.einsum("kb,tbc->tkc", bary, v[f[rest]]).reshape(-1, 3)
        d = np.full(len(pts), np.inf)
        for p in pieces:
            np.minimum(d, p.signed_distance_lower_bound(pts), out=d)
        reach[rest] = np.maximum(d.reshape(len(rest), -1).max(axis=1), 0.0)
    return reach


def _uncovered_walls(v: np.ndarray, f: np.ndarray, pieces: list[ConvexPolyhedron],
                     name: str) -> list[ConvexPolyhedron]:
    """Thin walls over the triangles of the surface that the pieces do not cover (that
    reach beyond them by more than ``COVER_TOL`` x the size, :func:`_cover_reach`). With
    the walls, pieces and walls together contain the surface."""
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    out = _cover_reach(v, f, pieces) > COVER_TOL * size
    if not out.any():
        return []
    return plane_walls(v[f[out]], name, size)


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
    """Connected components of a merged mesh (see :func:`_component_labels`)."""
    f = np.asarray(mesh.faces)
    if len(f) == 0:
        return []
    lab = _component_labels(np.asarray(mesh.vertices), f)
    out = []
    for c in np.unique(lab):
        sub = f[lab == c]
        used, inv2 = np.unique(sub, return_inverse=True)
        out.append(_trimesh(np.asarray(mesh.vertices)[used], inv2.reshape(-1, 3)))
    return out


def _component_labels(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Component label per face: faces joined across MANIFOLD edges (edges of exactly two
    faces), so that solids touching along an edge or at a corner (boxes stacked in one
    file) stay separate components. Two solids sharing a whole face triangle for triangle
    give coincident face pairs of opposite winding: such a face joins the one other face
    that uses one of its edges the other way round (its own solid), not its twin. An edge
    of an ODD number of faces (three or more) is a sheet meeting a surface (a wall standing
    on a floor): nothing is paired around it. (trimesh's own ``split`` needs networkx.)"""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nf = len(f)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])        # directed edges
    fid = np.tile(np.arange(nf), 3)
    e = np.sort(d, axis=1)
    _, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    two = cnt[inv] == 2
    o = np.argsort(inv[two], kind="stable")
    pairs = [fid[two][o].reshape(-1, 2)]
    many = np.flatnonzero((cnt[inv] > 2) & (cnt[inv] % 2 == 0))
    if len(many):
        pairs.append(_pair_around_edges(v, f, d, fid, inv, many))
    pr = np.vstack(pairs)
    g = coo_matrix((np.ones(len(pr)), (pr[:, 0], pr[:, 1])), shape=(nf, nf))
    return connected_components(g, directed=False)[1]


def _sheet_faces(f: np.ndarray) -> np.ndarray:
    """Per face: does it use an edge of an odd number (>= 3) of faces? Such a mesh is made
    of surfaces (zero-thickness walls meeting), not of solids."""
    d = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, inv, cnt = np.unique(d, axis=0, return_inverse=True, return_counts=True)
    c = cnt[inv.reshape(-1)]
    odd = (c >= 3) & (c % 2 == 1)
    return odd.reshape(3, -1).any(axis=0)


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


def coacd_target_faces(n_faces: int) -> int:
    """The triangle count a component is simplified to before CoACD: grows with the mesh
    (a tenth of it) between ``COACD_MIN_FACES`` and ``COACD_MAX_FACES``."""
    return int(min(max(n_faces // 10, COACD_MIN_FACES), COACD_MAX_FACES))


def _coacd_parts(c: Any, name: str) -> tuple[list[np.ndarray], bool]:
    """CoACD's raw convex parts (vertex arrays) of a closed component (simplified first
    when big), and whether CoACD failed."""
    try:
        import coacd
    except ImportError:  # pragma: no cover - coacd is a runtime dependency
        raise ShapeError(f"obstacle {name!r}: a non-convex mesh needs coacd (pip install coacd), or "
                         f"mesh.decomposition: components or hull") from None
    coacd.set_log_level("error")
    cv, cf = np.asarray(c.vertices, dtype=np.float64), np.asarray(c.faces, dtype=np.int64)
    target = coacd_target_faces(len(cf))
    if len(cf) > target:
        try:
            s = c.simplify_quadric_decimation(face_count=target)
            if len(s.faces) >= 4:
                cv, cf = np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)
        except Exception:  # noqa: BLE001 - fast-simplification missing or failing: the full mesh
            pass
    try:
        parts = coacd.run_coacd(coacd.Mesh(cv, cf), **COACD_SETTINGS)
    except Exception:  # noqa: BLE001 - CoACD refuses some inputs: the hull, still conservative
        parts = []
    out = [np.asarray(pv, dtype=np.float64) for pv, _ in parts if len(pv) >= 4]
    return out, not out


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
