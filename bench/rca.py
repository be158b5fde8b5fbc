"""Benchmark: plain RCA (the paper's sweeps) against the accelerated solver.

Run by hand: ``.venv/bin/python bench/rca.py [--repeat N]``. Prints one table row per
case: iterations (sweeps + Newton iterations) mean/max, convergence, the best wall time of
``--repeat`` calls, and how far the two limits are apart.

Cases: the paper's worked example (edges e6, e7 of the box, section 3); random batches of
200 sequences x 6 general, non-parallel edges ("path": edges scattered along L1 L2, mostly
interior optima; "box": endpoints anywhere, many clamped optima); and an MGA-like
population of 200 random chromosomes over the paper's 12 box edges (edges share vertices,
so the kinks discussed in pathcoord_ros.core.legs.rca occur).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pathcoord_ros.core.legs.rca import rca_batch

L1 = np.array([3.0, 0.5, 0.5])
L2 = np.array([3.5, 4.0, 3.0])
BOX = np.array([[8, 1, -3], [2, 1, -3], [2, 3, -3], [8, 3, -3], [8, 1, 5], [2, 1, 5], [2, 3, 5], [8, 3, 5]],
               float)
EDGES = [(1, 2), (2, 3), (3, 4), (1, 4), (1, 5), (2, 6), (3, 7), (4, 8), (5, 6), (6, 7), (2, 7), (5, 8)]


def paper_case():
    a = np.array([[BOX[1], BOX[2]]])          # e6 = P2 P6, e7 = P3 P7
    b = np.array([[BOX[5], BOX[6]]])
    return L1, L2, a, b, None


def random_case(rng, B=200, L=6, kind="path"):
    S = rng.uniform(-1, 1, (B, 3))
    G = S + np.array([10.0, 0.0, 0.0]) + rng.uniform(-1, 1, (B, 3))
    if kind == "box":
        a = rng.uniform(-5, 5, (B, L, 3)) + [5, 0, 0]
        return S, G, a, rng.uniform(-5, 5, (B, L, 3)) + [5, 0, 0], None
    frac = np.linspace(0, 1, L + 2)[1:-1][None, :, None]
    c = S[:, None, :] + frac * (G - S)[:, None, :] + rng.normal(0, 1.0, (B, L, 3))
    u = rng.normal(size=(B, L, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    h = rng.uniform(1, 4, (B, L, 1))
    off = rng.uniform(-1, 1, (B, L, 1))
    return S, G, c + (off - 1) * h * u, c + (off + 1) * h * u, None


def box_population(rng, B=200, density=0.3):
    ea_all = np.array([BOX[i - 1] for i, _ in EDGES])
    eb_all = np.array([BOX[j - 1] for _, j in EDGES])
    bits = rng.random((B, 12)) < density
    L = max(int(bits.sum(axis=1).max()), 1)
    ea, eb = np.zeros((B, L, 3)), np.zeros((B, L, 3))
    mask = np.zeros((B, L), bool)
    for k in range(B):
        ids = np.flatnonzero(bits[k])
        rng.shuffle(ids)
        ea[k, : ids.size], eb[k, : ids.size], mask[k, : ids.size] = ea_all[ids], eb_all[ids], True
    return L1, L2, ea, eb, mask


def timed(case, repeat, **kw):
    S, G, a, b, mask = case
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        res = rca_batch(S, G, a, b, mask=mask, **kw)
        best = min(best, time.perf_counter() - t)
    return res, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cases = [
        ("paper example (1 x 2 edges)", paper_case()),
        ("random path 200 x 6", random_case(rng, kind="path")),
        ("random box 200 x 6", random_case(rng, kind="box")),
        ("random path 200 x 12", random_case(rng, L=12, kind="path")),
        ("paper box, 200 chromosomes", box_population(rng)),
    ]
    head = (f"{'case':30s} {'solver':6s} {'iter mean':>9s} {'iter max':>8s} {'sweeps':>7s} {'newton':>7s} "
            f"{'conv':>5s} {'time ms':>8s} {'speed-up':>8s} {'|dlen| max':>10s}")
    print(head)
    print("-" * len(head))
    for name, case in cases:
        plain, tp = timed(case, args.repeat, accelerate=False, max_iterations=100000)
        acc, ta = timed(case, args.repeat, accelerate=True)
        dlen = np.max(np.abs(plain.lengths - acc.lengths))
        for label, r, t, extra in (("plain", plain, tp, ""), ("accel", acc, ta, f"{tp / ta:8.1f}")):
            print(f"{name:30s} {label:6s} {r.iterations.mean():9.1f} {r.iterations.max():8d} "
                  f"{r.sweeps.mean():7.1f} {r.newton_steps.mean():7.1f} {r.converged.mean():5.2f} "
                  f"{1e3 * t:8.2f} {extra:>8s} {dlen if label == 'accel' else 0:10.1e}")
        if name.startswith("paper example"):
            print(f"{'':30s} length plain {plain.lengths[0]:.15f}, accel {acc.lengths[0]:.15f} "
                  f"(exact 5.519453539987164)")
        if name.startswith("paper box"):
            d = acc.lengths - plain.lengths
            print(f"{'':30s} accel - plain length: max {d.max():+.1e}, min {d.min():+.1e}")


if __name__ == "__main__":
    main()
