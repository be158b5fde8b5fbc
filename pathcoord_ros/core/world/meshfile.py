"""Reading mesh files: any format trimesh reads, scaled and transformed, with limits.

A stray or hostile file must not stall the loader: files larger than ``MAX_MESH_BYTES``
are refused before reading and meshes of more than ``MAX_MESH_TRIANGLES`` after it, each
with an error naming the obstacle and the file.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..base.errors import ShapeError

# Mesh files larger than this are refused before reading (a 200k-triangle binary STL is
# 10 MB; 128 MiB is ~2.7M triangles), so a stray file cannot stall the loader.
MAX_MESH_BYTES = 128 * 2**20
# Meshes with more triangles than this are refused after reading.
MAX_MESH_TRIANGLES = 3_000_000


def read_mesh_file(path: str | os.PathLike[str], name: str, scale: Any = (1.0, 1.0, 1.0),
                   transform: Any | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read any mesh trimesh reads (STL, OBJ, PLY, COLLADA .dae with pycollada, ...),
    scale it per axis and apply the 4x4 ``transform`` (after scaling): returns
    ``(vertices (V, 3), faces (F, 3))``, vertices not merged. Raises ShapeError naming
    the file on every problem ``.geometry.mesh_file_hull`` lists."""
    path = os.fspath(path)
    try:
        s = np.asarray(scale, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ShapeError(f"obstacle {name!r}: mesh scale must be 3 finite positive numbers, "
                         f"got {scale!r}") from None
    if s.shape == (1,):
        s = np.repeat(s, 3)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ShapeError(f"obstacle {name!r}: mesh scale must be 3 finite positive numbers, "
                         f"got {s.tolist()}")
    T = None
    if transform is not None:
        try:
            T = np.asarray(transform, dtype=np.float64)
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ShapeError(f"obstacle {name!r}: transform must be a finite 4x4 matrix")
    if os.path.isdir(path):
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} is a directory")
    if not os.path.isfile(path):
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} does not exist")
    try:
        size = os.path.getsize(path)
    except OSError as e:
        raise ShapeError(f"obstacle {name!r}: cannot read mesh file {path!r} ({e.strerror or e})") from None
    if size == 0:
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} is empty")
    if size > MAX_MESH_BYTES:
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} is {size / 2**20:.0f} MiB, more than "
                         f"the {MAX_MESH_BYTES / 2**20:.0f} MiB limit; simplify it first")
    if not os.access(path, os.R_OK):
        raise ShapeError(f"obstacle {name!r}: cannot read mesh file {path!r} (permission denied)")
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds
        why = " ".join(str(e).split()) or type(e).__name__
        raise ShapeError(f"obstacle {name!r}: cannot read mesh file {path!r} "
                         f"(not a mesh trimesh can read: {why})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.vertices) == 0 or len(loaded.faces) == 0:
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} holds no triangles")
    if len(loaded.faces) > MAX_MESH_TRIANGLES:
        raise ShapeError(f"obstacle {name!r}: mesh file {path!r} has {len(loaded.faces)} triangles, "
                         f"more than the limit of {MAX_MESH_TRIANGLES}; simplify it first")
    v = np.asarray(loaded.vertices, dtype=np.float64) * s
    if T is not None:
        v = v @ T[:3, :3].T + T[:3, 3]
    return v, np.asarray(loaded.faces, dtype=np.int64)
