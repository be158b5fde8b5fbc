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
