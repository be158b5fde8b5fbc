"""The test meshes of test/data/meshes, built from convex parts we know exactly.

Run ``python test/meshgen.py`` to rebuild the files (they are tracked; the tests read
them and compare against the parts below). Shapes:

- ``arch.stl``: two legs and a lintel, three touching boxes in one file (components);
- ``arch_clean.stl``: the same arch as ONE closed surface (the boundary of the union,
  on a grid), which only a decomposition (CoACD) can split;
- ``shelf.stl``: a shelving unit (back, two sides, bottom, middle shelf, top) with two
  open bays, boxes touching face to face;
- ``lwall.stl``: an L-shaped wall as one closed surface;
- ``table.stl``: a top on four legs (boxes);
- ``room.dae``: a surface mesh (COLLADA) of single-quad walls with a door gap, a floor
  and a table top, every polygon of zero thickness.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MESHES = HERE / "data" / "meshes"

ARCH_PARTS = [((-1.5, -0.5, 0.0), (-1.0, 0.5, 2.0)), ((1.0, -0.5, 0.0), (1.5, 0.5, 2.0)),
              ((-1.5, -0.5, 2.0), (1.5, 0.5, 2.5))]
SHELF_PARTS = [((0.0, 0.0, 0.0), (2.0, 0.1, 2.0)),        # back
               ((0.0, 0.1, 0.0), (0.1, 1.0, 2.0)),        # left side
               ((1.9, 0.1, 0.0), (2.0, 1.0, 2.0)),        # right side
               ((0.1, 0.1, 0.0), (1.9, 1.0, 0.1)),        # bottom
               ((0.1, 0.1, 0.95), (1.9, 1.0, 1.05)),      # middle shelf
               ((0.1, 0.1, 1.9), (1.9, 1.0, 2.0))]        # top
LWALL_PARTS = [((0.0, 0.0, 0.0), (3.0, 0.5, 2.0)), ((0.0, 0.5, 0.0), (0.5, 3.0, 2.0))]
TABLE_PARTS = [((0.0, 0.0, 0.9), (2.0, 1.0, 1.0))] + [
    ((x, y, 0.0), (x + 0.1, y + 0.1, 0.9)) for x in (0.0, 1.9) for y in (0.0, 0.9)]

# Room 4 x 4 x 2.5 m; the wall at y = 0 has a door 1 m wide (x in [1.5, 2.5]), 2 m high.
ROOM_QUADS = [
    [(0, 0, 0), (1.5, 0, 0), (1.5, 0, 2.5), (0, 0, 2.5)],          # south wall, left of the door
    [(2.5, 0, 0), (4, 0, 0), (4, 0, 2.5), (2.5, 0, 2.5)],          # south wall, right of the door
    [(1.5, 0, 2.0), (2.5, 0, 2.0), (2.5, 0, 2.5), (1.5, 0, 2.5)],  # above the door
    [(4, 0, 0), (4, 4, 0), (4, 4, 2.5), (4, 0, 2.5)],              # east
    [(4, 4, 0), (0, 4, 0), (0, 4, 2.5), (4, 4, 2.5)],              # north
    [(0, 4, 0), (0, 0, 0), (0, 0, 2.5), (0, 4, 2.5)],              # west
    [(0, 0, 0), (4, 0, 0), (4, 4, 0), (0, 4, 0)],                  # floor
    [(2.5, 2.5, 0.8), (3.5, 2.5, 0.8), (3.5, 3.5, 0.8), (2.5, 3.5, 0.8)],  # table top
]


def box_mesh(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box as 8 vertices and 12 outward triangles."""
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    return np.asarray(b.vertices) + (lo + hi) / 2, np.asarray(b.faces)


def boxes_mesh(parts) -> tuple[np.ndarray, np.ndarray]:
    """Several boxes in one mesh (one component each)."""
    vs, fs, n = [], [], 0
    for lo, hi in parts:
        v, f = box_mesh(lo, hi)
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def union_surface(parts, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of the union of boxes whose corners lie on a grid of step ``h``: one
    closed surface (faces between filled and empty cells, two triangles each)."""
    lo = np.min([p[0] for p in parts], axis=0)
    hi = np.max([p[1] for p in parts], axis=0)
    n = np.round((hi - lo) / h).astype(int)
    occ = np.zeros(n + 2, dtype=bool)
    for a, b in parts:
        i0 = np.round((np.asarray(a) - lo) / h).astype(int) + 1
        i1 = np.round((np.asarray(b) - lo) / h).astype(int) + 1
        occ[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] = True
    verts: dict[tuple[int, int, int], int] = {}
    faces = []

    def vid(p):
        if p not in verts:
            verts[p] = len(verts)
        return verts[p]

    for ax in range(3):
        u, w = (ax + 1) % 3, (ax + 2) % 3
        d = np.diff(occ.astype(np.int8), axis=ax)   # +1: empty -> filled, -1: filled -> empty
        for idx in np.argwhere(d != 0):
            s = int(d[tuple(idx)])
            base = idx.copy()
            base[ax] += 1                            # the plane between cell idx and idx + 1
            corners = []
            for du, dw in ((0, 0), (1, 0), (1, 1), (0, 1)):
                c = base.copy()
                c[u] += du
                c[w] += dw
                corners.append(tuple(int(x) for x in c))
            q = [vid(c) for c in corners]
            # filled on the + side (s = +1): the outward normal is -ax
            if s > 0:
                q = q[::-1]
            faces += [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
    V = (np.array(sorted(verts, key=verts.get), dtype=float) - 1) * h + lo
    return V, np.array(faces, dtype=np.int64)


def quads_mesh(quads) -> tuple[np.ndarray, np.ndarray]:
    """Planar quads as two triangles each (shared corners not merged)."""
    V = np.array([p for q in quads for p in q], dtype=float)
    F = []
    for k in range(len(quads)):
        a = 4 * k
        F += [(a, a + 1, a + 2), (a, a + 2, a + 3)]
    return V, np.array(F, dtype=np.int64)


def write_all(out: Path = MESHES) -> None:
    import trimesh

    os.makedirs(out, exist_ok=True)
    for fname, (v, f) in {
        "arch.stl": boxes_mesh(ARCH_PARTS),
        "arch_clean.stl": union_surface(ARCH_PARTS, 0.5),
        "shelf.stl": boxes_mesh(SHELF_PARTS),
        "lwall.stl": union_surface(LWALL_PARTS, 0.5),
        "table.stl": boxes_mesh(TABLE_PARTS),
    }.items():
        trimesh.Trimesh(v, f, process=False).export(out / fname)
    v, f = quads_mesh(ROOM_QUADS)
    trimesh.Trimesh(v, f, process=False).export(out / "room.dae")


# ---------------------------------------------------------------------- buildings (issue 19)
# Scenes written to data/scenes/meshes/ (tracked, except the 200k-triangle rack, which
# ``ensure_big_meshes`` writes on demand: 10 MB is not worth a repository's history).
SCENES_MESHES = HERE.parent / "data" / "scenes" / "meshes"
#: Door openings of the building floor: 1.0 m wide, 2.1 m high.
DOOR_W, DOOR_H = 1.0, 2.1
FLOOR_H = 3.0


def _grid_wall(a, b, z0, z1, holes, cell: float, rng) -> list[np.ndarray]:
    """Triangles of the vertical wall from (a, z0) to (b, z1) (a, b: 2D ends) with the
    rectangular openings ``holes`` [(s0, s1, h0, h1)] (s along the wall from a, h height):
    a conforming grid whose columns and rows pass through every opening's sides, each cell
    outside the openings two triangles (diagonal chosen at random, as CAD exporters do)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(b - a))
    u = (b - a) / length
    ss = {0.0, length} | {s for h in holes for s in h[:2]}
    hs = {z0, z1} | {z for h in holes for z in h[2:]}
    ss, hs = _refined(sorted(ss), cell), _refined(sorted(hs), cell)
    tris = []
    for s0, s1 in zip(ss[:-1], ss[1:]):
        for h0, h1 in zip(hs[:-1], hs[1:]):
            sm, hm = (s0 + s1) / 2, (h0 + h1) / 2
            if any(o[0] < sm < o[1] and o[2] < hm < o[3] for o in holes):
                continue
            c = [np.r_[a + s * u, z] for s, z in ((s0, h0), (s1, h0), (s1, h1), (s0, h1))]
            if rng.random() < 0.5:
                tris += [np.array([c[0], c[1], c[2]]), np.array([c[0], c[2], c[3]])]
            else:
                tris += [np.array([c[0], c[1], c[3]]), np.array([c[1], c[2], c[3]])]
    return tris


def _refined(xs: list[float], cell: float) -> list[float]:
    out = [xs[0]]
    for x0, x1 in zip(xs[:-1], xs[1:]):
        k = max(1, int(np.ceil((x1 - x0) / cell - 1e-9)))
        out += [x0 + (x1 - x0) * i / k for i in range(1, k + 1)]
    return out


def _flat_grid(lo, hi, z, cell: float, rng) -> list[np.ndarray]:
    """A horizontal rectangle (floor or ceiling) as a grid of triangle pairs."""
    xs, ys = _refined([lo[0], hi[0]], cell), _refined([lo[1], hi[1]], cell)
    tris = []
    for x0, x1 in zip(xs[:-1], xs[1:]):
        for y0, y1 in zip(ys[:-1], ys[1:]):
            c = [np.array([x, y, z]) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            if rng.random() < 0.5:
                tris += [np.array([c[0], c[1], c[2]]), np.array([c[0], c[2], c[3]])]
            else:
                tris += [np.array([c[0], c[1], c[3]]), np.array([c[1], c[2], c[3]])]
    return tris


#: The building floor, 30 x 16 x 3 m: six rooms south (y 0-7) and six north (y 9-16) of a
#: corridor (y 7-9); each room's door to the corridor at ``BUILDING_DOORS``, and doors
#: between some neighbouring rooms. Walls are zero-thickness surfaces.
BUILDING_SIZE = (30.0, 16.0)
ROOM_XS = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
CORRIDOR = (7.0, 9.0)
#: door centres along the corridor walls (x), south then north
BUILDING_DOORS = ([2.0, 8.0, 12.0, 18.5, 21.5, 27.0], [3.0, 7.5, 13.0, 17.0, 23.5, 28.0])
#: doors between neighbouring rooms: (x of the partition, "S" or "N", centre y)
PARTITION_DOORS = [(10.0, "S", 2.0), (20.0, "S", 5.0), (5.0, "N", 14.0), (25.0, "N", 11.5)]
BUILDING_GOALS = [[2.5, 3.5, 1.0], [7.5, 2.0, 1.2], [13.0, 5.0, 1.0], [17.5, 1.5, 1.5], [23.0, 3.0, 1.0],
                  [28.0, 5.5, 1.2], [4.0, 8.0, 1.0], [15.0, 8.2, 1.8], [26.5, 7.8, 1.0], [2.0, 13.0, 1.2],
                  [8.0, 14.5, 1.0], [12.5, 11.0, 1.5], [18.0, 13.5, 1.0], [22.0, 12.0, 1.2], [27.5, 14.0, 1.0]]


def building_floor(cell: float = 0.8, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The building floor (``BUILDING_*``) as a soup of single triangles: every wall a
    conforming grid (cells up to ``cell``) around its door openings, a floor and a
    ceiling; no two triangles share a vertex (as exported by CAD tools that write one
    triangle at a time)."""
    rng = np.random.default_rng(seed)
    W, D = BUILDING_SIZE
    y0, y1 = CORRIDOR
    tris: list[np.ndarray] = []
    for a, b in (((0, 0), (W, 0)), ((W, 0), (W, D)), ((W, D), (0, D)), ((0, D), (0, 0))):
        tris += _grid_wall(a, b, 0.0, FLOOR_H, [], cell, rng)
    for y, doors in ((y0, BUILDING_DOORS[0]), (y1, BUILDING_DOORS[1])):
        holes = [(x - DOOR_W / 2, x + DOOR_W / 2, 0.0, DOOR_H) for x in doors]
        tris += _grid_wall((0, y), (W, y), 0.0, FLOOR_H, holes, cell, rng)
    for x in ROOM_XS[1:-1]:
        for side, (ya, yb) in (("S", (0.0, y0)), ("N", (y1, D))):
            holes = [(c - ya - DOOR_W / 2, c - ya + DOOR_W / 2, 0.0, DOOR_H)
                     for px, s, c in PARTITION_DOORS if px == x and s == side]
            tris += _grid_wall((x, ya), (x, yb), 0.0, FLOOR_H, holes, cell, rng)
    tris += _flat_grid((0, 0), (W, D), 0.0, 2.0, rng) + _flat_grid((0, 0), (W, D), FLOOR_H, 2.0, rng)
    order = rng.permutation(len(tris))
    V = np.array([tris[i] for i in order]).reshape(-1, 3)
    return V, np.arange(len(V)).reshape(-1, 3)


def room_with_opening(kind: str) -> tuple[np.ndarray, np.ndarray]:
    """A 4 x 4 x 2.5 m room (zero-thickness walls, floor, ceiling) whose south wall (y = 0)
    is ONE polygon with an opening, triangulated as a whole (a constrained Delaunay
    triangulation of the polygon, shapely): ``door`` a U-shaped wall (opening x 1.5-2.5, z 0-2),
    ``window`` a wall with a hole (x 1.5-2.5, z 1-2)."""
    if kind == "door":
        ring = [(0, 0), (1.5, 0), (1.5, 2), (2.5, 2), (2.5, 0), (4, 0), (4, 2.5), (0, 2.5)]
        holes = []
    elif kind == "window":
        ring = [(0, 0), (4, 0), (4, 2.5), (0, 2.5)]
        holes = [[(1.5, 1), (1.5, 2), (2.5, 2), (2.5, 1)]]
    else:
        raise ValueError(kind)
    import shapely

    cdt = shapely.constrained_delaunay_triangles(shapely.Polygon(ring, holes))
    south = [np.column_stack([np.asarray(t.exterior.coords)[:3, 0], np.zeros(3), np.asarray(t.exterior.coords)[:3, 1]])
             for t in cdt.geoms]
    quads = [[(4, 0, 0), (4, 4, 0), (4, 4, 2.5), (4, 0, 2.5)], [(4, 4, 0), (0, 4, 0), (0, 4, 2.5), (4, 4, 2.5)],
             [(0, 4, 0), (0, 0, 0), (0, 0, 2.5), (0, 4, 2.5)], [(0, 0, 0), (4, 0, 0), (4, 4, 0), (0, 4, 0)],
             [(0, 0, 2.5), (4, 0, 2.5), (4, 4, 2.5), (0, 4, 2.5)]]
    qv, qf = quads_mesh(quads)
    tris = south + list(qv[qf])
    V = np.array(tris).reshape(-1, 3)
    return V, np.arange(len(V)).reshape(-1, 3)


def noisy_scan(subdivisions: int = 4, holes: int = 6, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A scanned boulder: an ellipsoid (2.0 x 1.4 x 1.0 m semi-axes, standing on z = 0)
    tessellated as an icosphere (5120 triangles at 4 subdivisions), its surface displaced by
    smooth bumps (up to ~6 cm) and per-vertex noise (1 cm), with ``holes`` triangles
    missing where the scanner saw nothing (so it is not watertight)."""
    import trimesh

    rng = np.random.default_rng(seed)
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(s.vertices) * [2.0, 1.4, 1.0]
    nrm = np.asarray(s.vertex_normals)
    bump = 0.03 * (np.sin(3 * v[:, 0]) * np.cos(4 * v[:, 1]) + np.sin(5 * v[:, 2] + v[:, 0]))
    v = v + nrm * (bump + rng.normal(0.0, 0.01, len(v)))[:, None] + [0.0, 0.0, 1.0]
    f = np.asarray(s.faces)
    drop = rng.choice(len(f), size=holes, replace=False) if holes else []
    keep = np.ones(len(f), dtype=bool)
    keep[drop] = False
    return v, f[keep]


def rack_fine(subdivisions: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """The shared rack (data/scenes/meshes/rack.stl, 210 triangles) subdivided
    ``subdivisions`` times: 215 040 triangles at 5, the same solid finely tessellated."""
    import trimesh

    m = trimesh.load(SCENES_MESHES / "rack.stl", process=True)
    for _ in range(subdivisions):
        m = m.subdivide()
    return np.asarray(m.vertices), np.asarray(m.faces)


def _export(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    import trimesh

    trimesh.Trimesh(v, f, process=False).export(path)


def write_scene_meshes(out: Path = SCENES_MESHES) -> None:
    """The tracked building meshes of data/scenes/meshes (the shared rack and offices are
    copied there as they are)."""
    os.makedirs(out, exist_ok=True)
    _export(out / "building.obj", *building_floor())
    _export(out / "room_door.obj", *room_with_opening("door"))
    _export(out / "room_window.obj", *room_with_opening("window"))
    _export(out / "scan.ply", *noisy_scan())


def ensure_big_meshes(out: Path = SCENES_MESHES) -> Path:
    """``rack_200k.stl`` (the rack subdivided to 215 040 triangles), written when missing."""
    path = out / "rack_200k.stl"
    if not path.is_file():
        _export(path, *rack_fine())
    return path


if __name__ == "__main__":
    write_all()
    write_scene_meshes()
    ensure_big_meshes()
