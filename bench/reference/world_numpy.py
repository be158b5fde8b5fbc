"""The former numpy segment test of ``World`` (all obstacles against all segments, by
chunks), kept to measure the compiled test (``pathcoord_ros.core.world.spatial``) against.

Functions take a :class:`pathcoord_ros.core.world.world.World` and use its arrays and its
(unchanged) ``_interval`` and ``_seam_blocked`` helpers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_CHUNK_BYTES = 48 * 2**20


def _chunk(world, width: int) -> int:
    return max(256, _CHUNK_BYTES // (8 * 6 * max(1, width)))


def _clip(world, j: int, P: np.ndarray, D: np.ndarray) -> np.ndarray:
    s_lo, s_hi = world._interval(j, P, D, world.tol)
    length = np.sqrt(np.einsum("ij,ij->i", D, D))
    with np.errstate(invalid="ignore"):
        return (s_hi > s_lo) & ((s_hi - s_lo) * length > world.tol)


def _candidates(world, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    smin = np.minimum(P, Q)
    smax = np.maximum(P, Q)
    hi = world.aabb_max - world.tol
    lo = world.aabb_min + world.tol
    out = smin[:, None, 0] < hi[None, :, 0]
    out &= smax[:, None, 0] > lo[None, :, 0]
    for ax in (1, 2):
        out &= smin[:, None, ax] < hi[None, :, ax]
        out &= smax[:, None, ax] > lo[None, :, ax]
    return out


def _segment_chunks(world, P, Q):
    if len(P) == 0 or world.n_obstacles == 0:
        return
    step = _chunk(world, int(np.max(np.diff(world.facet_start))) + world.n_obstacles)
    for c0 in range(0, len(P), step):
        p, q = P[c0 : c0 + step], Q[c0 : c0 + step]
        yield c0, p, q, q - p, _candidates(world, p, q)


def segments_blocked(world, P: Any, Q: Any) -> np.ndarray:
    """The former ``World.segments_blocked``."""
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    Q = np.asarray(Q, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(P), dtype=bool)
    for c0, p, q, d, cand in _segment_chunks(world, P, Q):
        blocked = np.zeros(len(p), dtype=bool)
        for j in np.flatnonzero(cand.any(axis=0)):
            idx = np.flatnonzero(cand[:, j] & ~blocked)
            if len(idx):
                blocked[idx[_clip(world, j, p[idx], d[idx])]] = True
        if world._seams_on and not blocked.all():
            for ii, _, _ in world._seam_blocked(p, q, np.flatnonzero(~blocked)):
                blocked[ii] = True
        out[c0 : c0 + len(p)] = blocked
    return out


def segments_blocked_by(world, P: Any, Q: Any) -> np.ndarray:
    """The former ``World.segments_blocked_by``."""
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    Q = np.asarray(Q, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(P), world.n_obstacles), dtype=bool)
    for c0, p, q, d, cand in _segment_chunks(world, P, Q):
        for j in np.flatnonzero(cand.any(axis=0)):
            idx = np.flatnonzero(cand[:, j])
            out[c0 + idx, j] = _clip(world, j, p[idx], d[idx])
        if world._seams_on:
            for ii, j, k in world._seam_blocked(p, q, np.arange(len(p))):
                out[c0 + ii, j] = True
                out[c0 + ii, k] = True
    return out
