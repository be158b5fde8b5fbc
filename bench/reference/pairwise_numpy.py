"""The former numpy ``ellipse_sums`` of pathcoord_ros/core/pairwise.py, kept to test the
compiled one against (test/test_pairwise.py: the same sums to a few ulps)."""

from __future__ import annotations

import numpy as np


def ellipse_sums(world, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """min over each edge's points x of |p x| + |x q|, for every obstacle edge (E,).

    This is a one-node RCA in closed form: unfold about the edge's line, the minimiser is
    s* = (1 - gamma) s_p + gamma s_q with gamma = r_p / (r_p + r_q) (eq. 15-16), clamped.
    """
    ea = np.asarray(world.edge_a, dtype=float)
    eb = np.asarray(world.edge_b, dtype=float)
    d = eb - ea
    ln = np.linalg.norm(d, axis=1)
    u = d / np.maximum(ln, 1e-300)[:, None]
    sp = np.einsum("ij,ij->i", p - ea, u)
    sq = np.einsum("ij,ij->i", q - ea, u)
    rp = np.linalg.norm(p - ea - sp[:, None] * u, axis=1)
    rq = np.linalg.norm(q - ea - sq[:, None] * u, axis=1)
    den = rp + rq
    gamma = np.where(den > 0, rp / np.where(den > 0, den, 1.0), 0.5)
    s = np.clip((1 - gamma) * sp + gamma * sq, 0.0, ln)
    x = ea + s[:, None] * u
    return np.linalg.norm(x - p, axis=1) + np.linalg.norm(q - x, axis=1)
