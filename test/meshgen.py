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


if __name__ == "__main__":
    write_all()
