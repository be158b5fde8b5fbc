"""Seeded generators of benchmark scenes (shelf-like boxes or rock-like hulls).

Goals are drawn in free space (outside every obstacle, with a margin), so a generated
scene is always a valid input. Returns a scene dictionary in the INTERFACE.md format.
"""

from __future__ import annotations

import numpy as np


def generate_scene(n_goals: int, n_obstacles: int, kind: str = "shelf", seed: int = 0,
                   density: float = 0.08) -> dict:
    """A scene with ``n_obstacles`` obstacles and ``n_goals`` goals in a cube-ish workspace.

    ``density`` is the rough fraction of the workspace volume the obstacles fill; the
    workspace grows with the obstacle count so that scenes stay comparable.
    """
    rng = np.random.default_rng(seed)
    side = max(6.0, (n_obstacles * 2.0 / max(density, 1e-3)) ** (1 / 3))
    obstacles = []
    boxes = []
    for k in range(n_obstacles):
        if kind == "shelf":
            size = rng.uniform([0.6, 1.5, 1.0], [1.5, 4.0, 3.0])
            if rng.random() < 0.5:
                size = size[[1, 0, 2]]
            lo = rng.uniform([0, 0, 0], [side - size[0], side - size[1], max(side / 3 - size[2], 0.1)])
            hi = lo + size
            obstacles.append({"name": f"shelf_{k:03d}", "box": {"min": lo.round(4).tolist(),
                                                                 "max": hi.round(4).tolist()}})
            boxes.append((lo, hi))
        else:
            c = rng.uniform([0, 0, 0], [side, side, side / 2])
            r = rng.uniform(0.4, 1.2)
            pts = c + rng.normal(size=(10, 3)) * r * rng.uniform(0.5, 1.0, size=3)
            obstacles.append({"name": f"rock_{k:03d}", "vertices": pts.round(4).tolist()})
            boxes.append((pts.min(axis=0), pts.max(axis=0)))
    zmax = side / 3 + 1.0 if kind == "shelf" else side / 2 + 1.0
    goals = []
    margin = 0.2
    while len(goals) < n_goals:
        g = rng.uniform([-0.5, -0.5, 0.1], [side + 0.5, side + 0.5, zmax])
        if all(np.any(g < lo - margin) or np.any(g > hi + margin) for lo, hi in boxes):
            goals.append(g.round(4).tolist())
    return {"frame_id": "map", "obstacles": obstacles, "goals": goals}


def generate_dense_scene(kind: str = "shelf", seed: int = 0, n_goals: int = 13) -> dict:
    """A dense clutter scene like ``data/scenes/dense_shelves.yaml`` / ``dense_rocks.yaml``:
    24 boxes with sides of 0.4-2.5 m in a 12.3 x 12.3 x 5 m room (``kind="shelf"``), or 18
    rocks (hulls of 10 normal points, 1-7 m across) in a 11 x 10.5 x 6 m volume
    (``kind="rock"``), and ``n_goals`` goals in the free space between them (at least
    0.2 m outside every box; outside every rock's hull by 0.1 m), so that most legs bend
    over several obstacles and several homotopy classes compete."""
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(seed)
    obstacles = []
    tests = []            # per obstacle: (A, b) with A x + b <= 0 inside
    if kind == "shelf":
        room = np.array([12.3, 12.3, 5.0])
        for k in range(24):
            size = rng.uniform(0.4, 2.5, size=3)
            size[2] = min(size[2], 0.7 * room[2])
            lo = rng.uniform(0.0, 1.0, size=3) * (room - size)
            hi = lo + size
            obstacles.append({"name": f"s{k}", "box": {"min": lo.round(4).tolist(), "max": hi.round(4).tolist()}})
            A = np.vstack([np.eye(3), -np.eye(3)])
            tests.append((A, np.r_[-hi, lo] - 0.2))
        g_lo, g_hi = np.array([-0.3, -0.3, 0.2]), np.array([12.3, 12.3, 4.2])
    else:
        for k in range(18):
            c = rng.uniform([0.0, 0.5, 0.3], [11.0, 10.5, 6.0])
            r = rng.uniform(0.7, 1.5)
            pts = c + rng.normal(size=(10, 3)) * r * rng.uniform(0.5, 1.2, size=3)
            pts = pts.round(4)
            obstacles.append({"name": f"r{k}", "vertices": pts.tolist()})
            h = ConvexHull(pts)
            tests.append((h.equations[:, :3], h.equations[:, 3] - 0.1))
        g_lo, g_hi = np.array([-0.7, 0.0, -1.0]), np.array([10.5, 10.6, 6.2])
    goals: list[list[float]] = []
    while len(goals) < n_goals:
        g = rng.uniform(g_lo, g_hi).round(4)
        if all(np.any(A @ g + b > 0) for A, b in tests):
            goals.append(g.tolist())
    return {"frame_id": "map", "obstacles": obstacles, "goals": goals}


def generate_building(rooms_x: int = 10, rooms_y: int = 8, n_goals: int = 10, seed: int = 0,
                      room: float = 5.0, thickness: float = 0.12, height: float = 3.0,
                      door: float = 1.0) -> dict:
    """A building floor of ``rooms_x x rooms_y`` rooms as thin wall slabs (boxes
    ``thickness`` thick, ``height`` high): every wall between two rooms has a door
    ``door`` wide (at a random place along it), the outer walls none; ``n_goals`` goals in
    random rooms, 0.5 m from the walls, at mid height. Hundreds of slabs, as a building
    model's walls come; each wall with a door is two slabs, plus a lintel over the door."""
    rng = np.random.default_rng(seed)
    obstacles = []
    t2 = thickness / 2

    def slab(name: str, lo: list[float], hi: list[float]) -> None:
        obstacles.append({"name": name, "box": {"min": [round(v, 4) for v in lo], "max": [round(v, 4) for v in hi]}})

    for ix in range(rooms_x + 1):                  # walls along y, at x = ix * room
        x = ix * room
        for iy in range(rooms_y):
            y0, y1 = iy * room, (iy + 1) * room
            if 0 < ix < rooms_x:
                d = rng.uniform(y0 + 0.6, y1 - 0.6 - door)
                slab(f"wx{ix}_{iy}a", [x - t2, y0, 0], [x + t2, d, height])
                slab(f"wx{ix}_{iy}b", [x - t2, d + door, 0], [x + t2, y1, height])
                slab(f"wx{ix}_{iy}l", [x - t2, d, 2.1], [x + t2, d + door, height])
            else:
                slab(f"wx{ix}_{iy}", [x - t2, y0, 0], [x + t2, y1, height])
    for iy in range(rooms_y + 1):                  # walls along x, at y = iy * room
        y = iy * room
        for ix in range(rooms_x):
            x0, x1 = ix * room + t2, (ix + 1) * room - t2
            if 0 < iy < rooms_y:
                d = rng.uniform(x0 + 0.6, x1 - 0.6 - door)
                slab(f"wy{iy}_{ix}a", [x0, y - t2, 0], [d, y + t2, height])
                slab(f"wy{iy}_{ix}b", [d + door, y - t2, 0], [x1, y + t2, height])
                slab(f"wy{iy}_{ix}l", [d, y - t2, 2.1], [d + door, y + t2, height])
            else:
                slab(f"wy{iy}_{ix}", [x0, y - t2, 0], [x1, y + t2, height])
    goals = []
    for _ in range(n_goals):
        ix, iy = int(rng.integers(rooms_x)), int(rng.integers(rooms_y))
        g = [ix * room + rng.uniform(0.5, room - 0.5), iy * room + rng.uniform(0.5, room - 0.5), 1.2]
        goals.append([round(v, 4) for v in g])
    return {"frame_id": "map", "obstacles": obstacles, "goals": goals}
