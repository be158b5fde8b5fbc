"""Tests of the Recursive Compensation Algorithm (pathcoord_ros.core.legs.rca).

They check the paper's theory (eqs. 14-24 and 44-58, Theorems 2.1-2.3), not only answers:
the matrix form of a sweep, the spectral radius, the geometric (Cauchy) decay of the steps,
the straight-when-unfolded limit, and global optimality against an independent convex
solver (scipy) on general, non-parallel edge sequences.
"""

from __future__ import annotations

import numpy as np
import pytest
from common import load_reference
from scipy.optimize import minimize, minimize_scalar

from pathcoord_ros.core.base.errors import InputError
from pathcoord_ros.core.legs.rca import path_length, rca, rca_batch, rca_matrix, rca_ragged, rca_sweep

# ----------------------------------------------------------------------------- helpers


def length_and_grad(t, start, goal, a, b):
    """Independent reference: length of start -> a + t (b - a) -> goal and its t-gradient."""
    d = b - a
    P = np.vstack([start, a + t[:, None] * d, goal])
    seg = np.diff(P, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    e = seg / np.maximum(ln, 1e-300)[:, None]
    g = np.einsum("ik,ik->i", d, e[:-1] - e[1:])
    return ln.sum(), g


def scipy_min_length(start, goal, a, b, rng, starts=4):
    """Best L-BFGS-B minimum of the path length over the box from several starting points."""
    n = a.shape[0]
    best = np.inf
    inits = [np.full(n, 0.5)] + [rng.uniform(0, 1, n) for _ in range(starts - 1)]
    for x0 in inits:
        res = minimize(length_and_grad, x0, args=(start, goal, a, b), jac=True, method="L-BFGS-B",
                       bounds=[(0.0, 1.0)] * n, options={"ftol": 1e-16, "gtol": 1e-13, "maxiter": 20000})
        best = min(best, float(res.fun))
    return best


def random_sequences(rng, B, L, kind="path"):
    """B random edge sequences of L general (non-parallel) edges between a start and a goal."""
    S = rng.uniform(-1, 1, (B, 3))
    G = S + np.array([10.0, 0.0, 0.0]) + rng.uniform(-1, 1, (B, 3))
    if kind == "box":                        # endpoints anywhere: many clamped optima
        a = rng.uniform(-5, 5, (B, L, 3)) + [5, 0, 0]
        b = rng.uniform(-5, 5, (B, L, 3)) + [5, 0, 0]
        return S, G, a, b
    frac = np.linspace(0, 1, L + 2)[1:-1][None, :, None]
    c = S[:, None, :] + frac * (G - S)[:, None, :] + rng.normal(0, 1.0, (B, L, 3))
    u = rng.normal(size=(B, L, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    h = rng.uniform(1, 4, (B, L, 1))
    off = rng.uniform(-1, 1, (B, L, 1))
    return S, G, c + (off - 1) * h * u, c + (off + 1) * h * u


def parallel_sequence(rng, n, direction=(0.0, 0.0, 1.0)):
    """n edges parallel to ``direction`` (the paper's projection subspace), long enough that
    no node is ever clamped; returns start, goal, edges, gammas (eq. 15) and mu_1, mu_2."""
    w = np.asarray(direction, float)
    w /= np.linalg.norm(w)
    # orthonormal frame (p, q, w): omega lives in the (p, q) plane, phi along w
    p = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    p /= np.linalg.norm(p)
    q = np.cross(w, p)
    xy = np.cumsum(rng.uniform(0.5, 2.0, (n + 2, 2)) * rng.choice([-1, 1], (n + 2, 2)), axis=0)
    phi_end = rng.uniform(-3, 3, 2)
    start = xy[0, 0] * p + xy[0, 1] * q + phi_end[0] * w
    goal = xy[-1, 0] * p + xy[-1, 1] * q + phi_end[1] * w
    base = xy[1:-1, 0:1] * p + xy[1:-1, 1:2] * q
    a = base - 50.0 * w
    b = base + 50.0 * w
    r = np.linalg.norm(np.diff(xy, axis=0), axis=1)     # distances between consecutive lines
    gamma = r[:-1] / (r[:-1] + r[1:])
    return start, goal, a, b, gamma, phi_end, w


def phi(nodes, w):
    return nodes @ w


# ----------------------------------------------------------------------------- the paper's example

L1 = np.array([3.0, 0.5, 0.5])
L2 = np.array([3.5, 4.0, 3.0])
E6 = (np.array([2.0, 1.0, -3.0]), np.array([2.0, 1.0, 5.0]))   # P2 P6
E7 = (np.array([2.0, 3.0, -3.0]), np.array([2.0, 3.0, 5.0]))   # P3 P7


@pytest.mark.parametrize("accelerate", [False, True])
def test_paper_example(accelerate):
    res = rca(L1, L2, np.array([E6[0], E7[0]]), np.array([E6[1], E7[1]]), accelerate=accelerate)
    assert res.converged[0]
    # the paper's printed figure, and the exact unfolded straight line (independent of RCA)
    assert abs(res.lengths[0] - 5.519453540) < 1e-8
    r = [np.hypot(1.0, 0.5), 2.0, np.hypot(1.5, 1.0)]           # L1-e6, e6-e7, e7-L2 distances
    exact = np.hypot(sum(r), L2[2] - L1[2])
    assert abs(res.lengths[0] - exact) < 1e-12
    assert abs(exact - 5.519453539987164) < 1e-14
    z1 = L1[2] + (L2[2] - L1[2]) * r[0] / sum(r)
    z2 = L1[2] + (L2[2] - L1[2]) * (r[0] + r[1]) / sum(r)
    np.testing.assert_allclose(res.nodes[0], [[2, 1, z1], [2, 3, z2]], atol=1e-10)
    np.testing.assert_allclose(res.nodes[0], [[2, 1, 1.068013230349866], [2, 3, 2.0841061864951236]],
                               atol=1e-8)
    np.testing.assert_allclose(res.t[0], (np.array([z1, z2]) + 3.0) / 8.0, atol=1e-12)


# ----------------------------------------------------------------------------- Theorem 2.1 / eqs. 21-24


def test_rca_matrix_spectral_radius_below_one():
    rng = np.random.default_rng(11)
    for n in range(1, 13):
        for _ in range(20):
            g = rng.uniform(1e-3, 1 - 1e-3, n)
            Gam, Lam = rca_matrix(g)
            assert Gam.shape == (n, n) and Lam.shape == (n, 2)
            rho = np.max(np.abs(np.linalg.eigvals(Gam)))
            assert rho < 1.0
            # Gauss-Seidel form of eqs. 16-20: (I - E) Psi(k+1) = F Psi(k) + [(1-g1) mu1, .., gn mu2]
            E = np.diag(1.0 - g[1:], -1)
            F = np.diag(g[:-1], 1)
            M = np.linalg.inv(np.eye(n) - E)
            inp = np.zeros((n, 2))
            inp[0, 0] = 1.0 - g[0]
            inp[-1, 1] += g[-1]
            np.testing.assert_allclose(Gam, M @ F, atol=1e-14)
            np.testing.assert_allclose(Lam, M @ inp, atol=1e-14)
            # the first column of Gamma is zero (phi_1(k+1) does not use phi_1(k)) ...
            assert np.all(Gam[:, 0] == 0.0)
            # ... and, the system being tridiagonal (consistently ordered), the Gauss-Seidel
            # radius is the square of the Jacobi radius (Young), a sharper form of Theorem 2.1
            rho_j = np.max(np.abs(np.linalg.eigvals(E + F)))
            assert abs(rho - rho_j ** 2) < 1e-9
    # a fixed point Psi* = (I - Gamma)^-1 Lambda U exists and reproduces eq. 16
    g = rng.uniform(0.1, 0.9, 5)
    Gam, Lam = rca_matrix(g)
    U = np.array([1.3, -0.4])
    psi = np.linalg.solve(np.eye(5) - Gam, Lam @ U)
    full = np.concatenate([[U[0]], psi, [U[1]]])
    np.testing.assert_allclose(psi, (1 - g) * full[:-2] + g * full[2:], atol=1e-12)
    assert rca_matrix(np.zeros(0))[0].shape == (0, 0)


def test_rca_matrix_two_nodes_closed_form():
    """Eqs. 50-56: Gamma = [[0, g1], [0, alpha]] and Phi(k) = Gamma^k in closed form."""
    g1, g2 = 0.3, 0.6
    Gam, Lam = rca_matrix([g1, g2])
    alpha = g1 * (1 - g2)
    np.testing.assert_allclose(Gam, [[0, g1], [0, alpha]], atol=1e-15)
    np.testing.assert_allclose(Lam, [[1 - g1, 0], [(1 - g1) * (1 - g2), g2]], atol=1e-15)
    for k in range(0, 6):
        delta = 1.0 if k == 0 else 0.0
        phi_k = np.array([[delta, -(delta - alpha ** k) / (1 - g2)], [0.0, alpha ** k]])
        np.testing.assert_allclose(np.linalg.matrix_power(Gam, k), phi_k, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_sweep_is_the_state_space_equation(n):
    """On parallel edges one sweep is Psi(k+1) = Gamma Psi(k) + Lambda U (eq. 22), and k
    sweeps are the general solution eq. 26."""
    rng = np.random.default_rng(100 + n)
    for direction in [(0, 0, 1), rng.normal(size=3)]:
        start, goal, a, b, gamma, mu, w = parallel_sequence(rng, n, direction)
        Gam, Lam = rca_matrix(gamma)
        U = mu
        t = rng.uniform(0.45, 0.55, n)[None]
        psi0 = phi(a + t[0, :, None] * (b - a), w)
        psi = psi0.copy()
        for k in range(1, 6):
            t = rca_sweep(start, goal, a[None], b[None], t)
            got = phi(a + t[0, :, None] * (b - a), w)
            np.testing.assert_allclose(got, Gam @ psi + Lam @ U, atol=1e-10)
            psi = got
            closed = np.linalg.matrix_power(Gam, k) @ psi0 + sum(
                np.linalg.matrix_power(Gam, k - 1 - j) @ Lam @ U for j in range(k))
            np.testing.assert_allclose(got, closed, atol=1e-10)


# ----------------------------------------------------------------------------- eq. 44 / Theorem 2.3


@pytest.mark.parametrize("accelerate", [False, True])
def test_limit_satisfies_eq44_on_parallel_edges(accelerate):
    rng = np.random.default_rng(7)
    checked = 0
    for n in range(1, 9):
        for direction in [(0, 0, 1), (1, 0, 0), rng.normal(size=3)]:
            start, goal, a, b, gamma, mu, w = parallel_sequence(rng, n, direction)
            res = rca(start, goal, a, b, accelerate=accelerate)
            assert res.converged[0]
            assert np.all((res.t[0] > 0.01) & (res.t[0] < 0.99))       # nothing clamped
            ph = np.concatenate([[mu[0]], phi(res.nodes[0], w), [mu[1]]])
            den = ph[2:] - ph[:-2]
            ok = np.abs(den) > 0.05
            lhs = (ph[1:-1] - ph[:-2])[ok] / den[ok]
            np.testing.assert_allclose(lhs, gamma[ok], atol=1e-9)
            checked += ok.sum()
            # the limit is the fixed point of eq. 22: Psi* = (I - Gamma)^-1 Lambda U
            Gam, Lam = rca_matrix(gamma)
            np.testing.assert_allclose(ph[1:-1], np.linalg.solve(np.eye(n) - Gam, Lam @ mu), atol=1e-9)
    assert checked > 20


# ----------------------------------------------------------------------------- Theorem 2.2


def _step_sequence(start, goal, a, b, t, sweeps):
    """phi(k) (node positions) for k = 0..sweeps and the step sizes max |N(k+1) - N(k)|."""
    nodes = [a + t[0, :, None] * (b - a)]
    for _ in range(sweeps):
        t = rca_sweep(start, goal, a[None], b[None], t)
        nodes.append(a + t[0, :, None] * (b - a))
    nodes = np.array(nodes)
    steps = np.max(np.linalg.norm(np.diff(nodes, axis=0), axis=2), axis=1)
    return nodes, steps


def test_steps_shrink_geometrically_parallel():
    """Cauchy (Theorem 2.2): on parallel edges the step ratio tends to rho(Gamma)."""
    rng = np.random.default_rng(3)
    for n in (2, 4, 6):
        start, goal, a, b, gamma, mu, w = parallel_sequence(rng, n)
        rho = np.max(np.abs(np.linalg.eigvals(rca_matrix(gamma)[0])))
        _, steps = _step_sequence(start, goal, a, b, np.full((1, n), 0.2), 400)
        window = np.flatnonzero((steps[:-1] > 1e-9) & (np.arange(steps.size - 1) > 5))
        assert window.size > 3
        ratios = steps[window + 1] / steps[window]
        assert np.all(ratios < 1.0)
        assert abs(ratios[-1] - rho) < 1e-3
        # geometric bound of a Cauchy sequence: steps[k] <= C rho'^k for rho' slightly above rho
        k = np.arange(steps.size)
        live = steps > 1e-12
        assert np.all(steps[live] <= steps[0] * 50 * (rho + 1e-3) ** k[live] + 1e-12)


def test_steps_shrink_geometrically_non_parallel():
    rng = np.random.default_rng(5)
    tested = 0
    for _ in range(60):
        if tested == 4:
            break
        S, G, a, b = random_sequences(rng, 1, 4)
        final = rca(S[0], G[0], a[0], b[0], accelerate=True)
        if np.any((final.t[0] < 1e-6) | (final.t[0] > 1 - 1e-6)):
            continue                         # keep interior optima: a fixed active set
        nodes, steps = _step_sequence(S[0], G[0], a[0], b[0], np.full((1, 4), 0.5), 400)
        window = np.flatnonzero((steps[:-1] > 1e-10) & (np.arange(steps.size - 1) > 10))
        if window.size < 10:
            continue
        ratios = steps[window + 1] / steps[window]
        q = ratios.max()
        assert q < 1.0
        assert np.ptp(ratios[-5:]) < 0.05                   # linear convergence, settled rate
        # Cauchy tail bound: |N(k) - N*| <= steps[k] q / (1 - q)
        err = np.max(np.linalg.norm(nodes[:-1] - final.nodes[0], axis=2), axis=1)
        kk = window[window > window[0] + 3]
        assert np.all(err[kk + 1] <= steps[kk] * q / (1 - q) * 1.01 + 1e-11)
        tested += 1
    assert tested >= 3


def test_single_compensation_is_the_exact_line_minimiser():
    """Eq. 14-16 in 3D: one compensation puts the node at the exact minimiser of
    |N_{i-1} N| + |N N_{i+1}| over the (clamped) edge, for non-parallel neighbours."""
    rng = np.random.default_rng(9)
    for _ in range(30):
        p, q, a, b = rng.uniform(-3, 3, (4, 3))
        t = rca_sweep(p, q, a[None, None], b[None, None], np.array([[0.5]]))[0, 0]
        def f(x, p=p, q=q, a=a, b=b):
            return np.linalg.norm(a + x * (b - a) - p) + np.linalg.norm(a + x * (b - a) - q)

        ref = minimize_scalar(f, bounds=(0, 1), method="bounded", options={"xatol": 1e-12})
        cands = [ref.x, 0.0, 1.0]
        best = min(f(c) for c in cands)
        assert f(t) <= best + 1e-12
        # one edge: a single sweep is already the limit (Gamma = [0], eq. 17)
        res = rca(p, q, a[None], b[None], accelerate=False)
        assert abs(res.t[0, 0] - t) < 1e-12


# ----------------------------------------------------------------------------- general edges


def test_random_non_parallel_matches_scipy():
    rng = np.random.default_rng(2024)
    B, L = 32, 8
    S, G, a, b = random_sequences(rng, B, L, kind="path")
    S2, G2, a2, b2 = random_sequences(rng, B, L, kind="box")
    S, G, a, b = (np.concatenate(x) for x in ((S, S2), (G, G2), (a, a2), (b, b2)))
    n = np.tile(np.arange(1, L + 1), 2 * B // L + 1)[: 2 * B]
    mask = np.arange(L)[None, :] < n[:, None]
    acc = rca_batch(S, G, a, b, mask=mask)
    plain = rca_batch(S, G, a, b, mask=mask, accelerate=False)
    assert acc.converged.all() and plain.converged.all()
    np.testing.assert_allclose(acc.lengths, plain.lengths, atol=1e-9, rtol=0)
    np.testing.assert_allclose(acc.nodes, plain.nodes, atol=1e-6, rtol=0)
    clamped = 0
    for k in range(2 * B):
        m = n[k]
        ref = scipy_min_length(S[k], G[k], a[k, :m], b[k, :m], rng, starts=3)
        assert acc.lengths[k] <= ref + 1e-12
        assert abs(acc.lengths[k] - ref) < 1e-9
        # KKT of the convex problem (independent of any solver): projected gradient ~ 0
        f, g = length_and_grad(acc.t[k, :m], S[k], G[k], a[k, :m], b[k, :m])
        assert abs(f - acc.lengths[k]) < 1e-12
        t = acc.t[k, :m]
        pg = np.where(t <= 0, np.minimum(g, 0), np.where(t >= 1, np.maximum(g, 0), g))
        assert np.max(np.abs(pg)) < 1e-7
        clamped += np.sum((t == 0) | (t == 1))
    assert clamped > 20                       # the set does exercise the bounds


def test_batch_equals_single_calls_and_padding():
    rng = np.random.default_rng(77)
    B, L = 25, 7
    S, G, a, b = random_sequences(rng, B, L)
    n = rng.integers(0, L + 1, B)
    n[:3] = [0, L, 1]
    mask = np.arange(L)[None, :] < n[:, None]
    a_pad = np.where(mask[..., None], a, np.nan)      # padding content must be ignored
    b_pad = np.where(mask[..., None], b, np.nan)
    for accelerate in (False, True):
        res = rca_batch(S, G, a_pad, b_pad, mask=mask, accelerate=accelerate)
        assert res.t.shape == (B, L) and res.nodes.shape == (B, L, 3)
        assert np.all(np.isfinite(res.nodes)) and np.all(np.isfinite(res.lengths))
        for k in range(B):
            m = n[k]
            one = rca(S[k], G[k], a[k, :m], b[k, :m], accelerate=accelerate)
            assert abs(one.lengths[0] - res.lengths[k]) < 1e-12
            np.testing.assert_allclose(one.t[0], res.t[k, :m], atol=1e-9)
            assert np.all(res.t[k, m:] == 0.0)
            prev = res.nodes[k, m - 1] if m else S[k]
            np.testing.assert_array_equal(res.nodes[k, m:], np.broadcast_to(prev, (L - m, 3)))
            # the reported length is the length of the reported polyline
            poly = np.vstack([S[k], res.nodes[k], G[k]])
            assert abs(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum() - res.lengths[k]) < 1e-12
        np.testing.assert_allclose(path_length(S, G, a_pad, b_pad, res.t, mask), res.lengths, atol=1e-12)


def test_zero_edge_rows():
    S = np.array([[0.0, 0, 0], [1, 2, 3]])
    G = np.array([[3.0, 4, 0], [1, 2, 3]])
    for accelerate in (False, True):
        res = rca_batch(S, G, np.zeros((2, 0, 3)), np.zeros((2, 0, 3)), accelerate=accelerate)
        np.testing.assert_allclose(res.lengths, [5.0, 0.0])
        assert res.converged.all() and res.t.shape == (2, 0) and res.nodes.shape == (2, 0, 3)
        res = rca_batch(S, G, np.ones((2, 3, 3)), 2 * np.ones((2, 3, 3)), mask=np.zeros((2, 3), bool),
                        accelerate=accelerate)
        np.testing.assert_allclose(res.lengths, [5.0, 0.0])
        np.testing.assert_array_equal(res.nodes, np.repeat(S[:, None, :], 3, axis=1))
        assert np.all(res.t == 0) and res.converged.all()
    empty = rca_batch(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4, 3)), np.zeros((0, 4, 3)))
    assert empty.lengths.shape == (0,)


@pytest.mark.parametrize("accelerate", [False, True])
def test_clamped_endpoint_optimum(accelerate):
    # the straight line L1 L2 passes below the edge: the optimum is its near end, t = 0
    res = rca([0, 0, 0], [10, 0, 0], [[5, 1, 0]], [[5, 3, 0]], accelerate=accelerate)
    assert res.t[0, 0] == 0.0
    assert abs(res.lengths[0] - 2 * np.hypot(5, 1)) < 1e-12
    # two edges, the first clamped at its far end (t = 1), the second interior
    a = np.array([[3.0, 2.0, -1.0], [7.0, -1.0, 2.0]])
    b = np.array([[3.0, 2.0, 1.0], [7.0, -1.0, 5.0]])
    res = rca([0, 0, 3], [10, 0, 3], a, b, accelerate=accelerate)
    assert res.t[0, 0] == 1.0 and 0 < res.t[0, 1] < 1
    # second node: straight unfolded line from the clamped node (3, 2, 1) to L2 about x=7, y=-1
    z = 2 + 3 * res.t[0, 1]
    assert abs(z - (1 + 2 * 5 / (5 + np.sqrt(10)))) < 1e-9
    ref = scipy_min_length(np.array([0, 0, 3.0]), np.array([10, 0, 3.0]), a, b, np.random.default_rng(1))
    assert abs(res.lengths[0] - ref) < 1e-10


@pytest.mark.parametrize("accelerate", [False, True])
def test_degenerate_geometry_is_finite(accelerate):
    # everything on one line: r_{i-1} + r_{i+1} = 0 in every compensation
    res = rca([0, 0, 0], [10, 0, 0], [[2, 0, 0], [6, 0, 0]], [[3, 0, 0], [8, 0, 0]], accelerate=accelerate)
    assert abs(res.lengths[0] - 10.0) < 1e-12 and res.converged[0]
    assert np.all(np.isfinite(res.t))
    # a zero-length edge is a fixed via point; start == goal; start lying on the first edge
    res = rca([0, 0, 0], [10, 0, 0], [[2, 1, 0], [5, 3, 0], [7, 1, 0]], [[2, 3, 0], [5, 3, 0], [7, 4, 0]],
              accelerate=accelerate)
    np.testing.assert_array_equal(res.nodes[0, 1], [5, 3, 0])
    assert res.t[0, 1] == 0.0
    assert abs(res.lengths[0] - (np.hypot(5, 3) + np.hypot(5, 3))) < 1e-9
    res = rca([1, 1, 1], [1, 1, 1], [[0, -1, 0]], [[0, 1, 0]], accelerate=accelerate)
    assert abs(res.lengths[0] - 2 * np.sqrt(2)) < 1e-12
    res = rca([0, 0, 0], [10, 0, 0], [[0, -1, 0], [5, 2, 0]], [[0, 1, 0], [5, 3, 0]], accelerate=accelerate)
    assert abs(res.lengths[0] - 2 * np.hypot(5, 2)) < 1e-12
    # large coordinates (e.g. UTM): the tolerance floor follows the coordinates' round-off
    off = np.array([4e5, -3e6, 120.0])
    res = rca(L1 + off, L2 + off, np.array([E6[0], E7[0]]) + off, np.array([E6[1], E7[1]]) + off,
              accelerate=accelerate)
    assert res.converged[0] and abs(res.lengths[0] - 5.519453539987164) < 1e-8


def test_rigid_motion_invariance():
    rng = np.random.default_rng(31)
    S, G, a, b = random_sequences(rng, 20, 5)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    off = rng.normal(size=3) * 10
    r0 = rca_batch(S, G, a, b)
    r1 = rca_batch(S @ Q.T + off, G @ Q.T + off, a @ Q.T + off, b @ Q.T + off)
    np.testing.assert_allclose(r0.lengths, r1.lengths, atol=1e-10, rtol=0)
    np.testing.assert_allclose(r0.t, r1.t, atol=1e-6)


def test_shared_vertex_kink():
    """Two edges meeting at a vertex, both nodes started on it: node-by-node compensation
    cannot leave (f is not differentiable there); the accelerated solver can."""
    a = np.zeros((2, 3))
    b = np.array([[10.0, 0, 0], [0, 10.0, 0]])
    S, G = np.array([6.0, -0.5, 0.5]), np.array([-0.5, 6.0, 0.5])
    exact = 1 + 6 * np.sqrt(2)           # x = y = 6 - 1/sqrt(2): 2 sqrt(0.5 + 0.5) + sqrt(2) x
    stuck = rca(S, G, a, b, accelerate=False, t0=np.zeros(2))
    assert np.all(stuck.t == 0) and stuck.lengths[0] > exact + 2     # the documented stall
    for t0 in (np.zeros(2), None):
        res = rca(S, G, a, b, accelerate=True, t0=t0)
        assert res.converged[0]
        assert abs(res.lengths[0] - exact) < 1e-10
        np.testing.assert_allclose(res.t[0], (6 - 1 / np.sqrt(2)) / 10, atol=1e-7)
    assert abs(rca(S, G, a, b, accelerate=False).lengths[0] - exact) < 1e-10   # from midpoints


def test_box_edge_population():
    """MGA-like population over the paper's box (edges share vertices, optima at vertices):
    the accelerated solver is never worse than plain RCA nor than scipy from several starts."""
    P = np.array([[8, 1, -3], [2, 1, -3], [2, 3, -3], [8, 3, -3],
                  [8, 1, 5], [2, 1, 5], [2, 3, 5], [8, 3, 5]], float)
    E = [(1, 2), (2, 3), (3, 4), (1, 4), (1, 5), (2, 6), (3, 7), (4, 8), (5, 6), (6, 7), (2, 7), (5, 8)]
    EA = np.array([P[i - 1] for i, _ in E])
    EB = np.array([P[j - 1] for _, j in E])
    rng = np.random.default_rng(4)
    B = 60
    bits = rng.random((B, 12)) < 0.3
    bits[0] = False
    bits[0, [5, 6]] = True                   # the paper's optimal chromosome 000001100000
    L = bits.sum(axis=1).max()
    ea, eb = np.zeros((B, L, 3)), np.zeros((B, L, 3))
    mask = np.zeros((B, L), bool)
    for k in range(B):
        ids = np.flatnonzero(bits[k])
        if k:
            rng.shuffle(ids)
        ea[k, : ids.size], eb[k, : ids.size], mask[k, : ids.size] = EA[ids], EB[ids], True
    acc = rca_batch(L1, L2, ea, eb, mask=mask)
    plain = rca_batch(L1, L2, ea, eb, mask=mask, accelerate=False, max_iterations=3000)
    assert acc.converged.all()
    assert abs(acc.lengths[0] - 5.519453539987164) < 1e-12
    assert np.all(acc.lengths <= plain.lengths + 1e-12)
    for k in range(B):
        m = mask[k].sum()
        if m:
            ref = scipy_min_length(L1, L2, ea[k, :m], eb[k, :m], rng, starts=3)
            assert acc.lengths[k] <= ref + 1e-9


# ----------------------------------------------------------------------------- API details


def test_iteration_budget_and_t0():
    rng = np.random.default_rng(8)
    S, G, a, b = random_sequences(rng, 5, 6)
    one = rca_batch(S, G, a, b, accelerate=False, max_iterations=1)
    assert np.all(one.iterations == 1) and not one.converged.any()
    np.testing.assert_allclose(one.t, rca_sweep(S, G, a, b, np.full((5, 6), 0.5)), atol=0)
    full = rca_batch(S, G, a, b, accelerate=False)
    again = rca_batch(S, G, a, b, accelerate=False, t0=full.t)
    assert np.all(again.iterations <= 2) and again.converged.all()
    np.testing.assert_allclose(again.lengths, full.lengths, atol=1e-12)
    assert np.all(full.last_step <= 1e-12)
    nothing = rca_batch(S, G, a, b, max_iterations=0)
    assert np.all(nothing.iterations == 0)
    np.testing.assert_allclose(nothing.t, 0.5)


def test_input_errors():
    a = np.zeros((2, 3, 3))
    with pytest.raises(InputError, match="edge_a"):
        rca_batch(np.zeros(3), np.zeros(3), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="edge_b"):
        rca_batch(np.zeros(3), np.zeros(3), a, np.zeros((2, 2, 3)))
    with pytest.raises(InputError, match="start"):
        rca_batch(np.zeros((3, 3)), np.zeros(3), a, a)
    with pytest.raises(InputError, match="prefix"):
        rca_batch(np.zeros(3), np.zeros(3), a, a, mask=np.array([[True, False, True], [True, True, True]]))
    with pytest.raises(InputError, match="non-finite"):
        rca_batch(np.zeros(3), np.array([0, np.nan, 0]), a, a)
    bad = a.copy()
    bad[1, 0, 0] = np.inf
    with pytest.raises(InputError, match="non-finite"):
        rca_batch(np.zeros(3), np.zeros(3), bad, a)
    with pytest.raises(InputError, match="t0"):
        rca_batch(np.zeros(3), np.zeros(3), a, a, t0=np.zeros(2))


# ----------------------------------------------------------------------------- compiled kernel


def box_chromosomes(rng, B, density=0.3):
    """An MGA-like population over the paper's 12 box edges (shared vertices: kinks occur)."""
    P = np.array([[8, 1, -3], [2, 1, -3], [2, 3, -3], [8, 3, -3], [8, 1, 5], [2, 1, 5], [2, 3, 5], [8, 3, 5]], float)
    E = [(1, 2), (2, 3), (3, 4), (1, 4), (1, 5), (2, 6), (3, 7), (4, 8), (5, 6), (6, 7), (2, 7), (5, 8)]
    ea_all = np.array([P[i - 1] for i, _ in E])
    eb_all = np.array([P[j - 1] for _, j in E])
    bits = rng.random((B, 12)) < density
    L = max(int(bits.sum(axis=1).max()), 1)
    ea, eb, mask = np.zeros((B, L, 3)), np.zeros((B, L, 3)), np.zeros((B, L), bool)
    for k in range(B):
        ids = rng.permutation(np.flatnonzero(bits[k]))
        ea[k, : ids.size], eb[k, : ids.size], mask[k, : ids.size] = ea_all[ids], eb_all[ids], True
    return ea, eb, mask


@pytest.mark.parametrize("accelerate", [True, False])
def test_compiled_kernel_agrees_with_the_numpy_implementation(accelerate):
    """The compiled per-row solver reproduces the former dense numpy solver (kept in
    bench/reference/rca_numpy.py): same lengths to 1e-12, the same iteration counts on
    almost every row (round-off decides some kink rows' paths, never their length)."""
    ref = load_reference("rca_numpy")
    rng = np.random.default_rng(7)
    kw = {"accelerate": accelerate} if accelerate else {"accelerate": False, "max_iterations": 100000}
    cases = [random_sequences(rng, 60, L, kind) + (None,) for L, kind in ((3, "path"), (8, "path"),
                                                                           (20, "path"), (6, "box"))]
    for _ in range(2):
        ea, eb, mask = box_chromosomes(rng, 150)
        cases.append((L1, L2, ea, eb, mask))
    for S, G, a, b, mask in cases:
        r0 = ref.rca_batch(S, G, a, b, mask=mask, **kw)
        r1 = rca_batch(S, G, a, b, mask=mask, **kw)
        assert np.max(np.abs(r0.lengths - r1.lengths)) < 1e-12
        assert np.mean(r0.iterations == r1.iterations) >= 0.9, np.mean(r0.iterations == r1.iterations)
        assert np.array_equal(r0.converged, r1.converged)
        assert np.max(np.abs(r0.nodes - r1.nodes)) < 1e-6     # flat optima: nodes may slide
    a = np.stack([E6[0], E7[0]])[None]
    b = np.stack([E6[1], E7[1]])[None]
    assert rca_batch(L1, L2, a, b, **kw).lengths[0] == ref.rca_batch(L1, L2, a, b, **kw).lengths[0]


def test_ragged_rows_equal_the_padded_batch():
    rng = np.random.default_rng(3)
    ea, eb, mask = box_chromosomes(rng, 80)
    res = rca_batch(L1, L2, ea, eb, mask=mask)
    off = np.r_[0, np.cumsum(mask.sum(axis=1))]
    rg = rca_ragged(L1, L2, ea[mask], eb[mask], off)
    assert np.array_equal(rg.lengths, res.lengths)
    assert np.array_equal(rg.t, res.t[mask])
    assert np.array_equal(rg.nodes, res.nodes[mask])
    with pytest.raises(InputError, match="offsets"):
        rca_ragged(L1, L2, ea[mask], eb[mask], off[::-1])


def test_long_edge_sequences_score_finite_in_the_mga():
    """No limit on the number of edges of a chromosome: 40 edges get a finite RCA length
    (formerly more than 24 scored as infinite)."""
    from pathcoord_ros.core.legs.mga import BatchEvaluator, PairProblem
    from pathcoord_ros.core.world.geometry import ConvexPolyhedron
    from pathcoord_ros.core.world.world import World

    boxes = [ConvexPolyhedron.box([3 * k, 2, 0], [3 * k + 1, 3, 1], f"b{k}") for k in range(4)]
    world = World(boxes)
    n = 40
    p, q = np.array([-1.0, 0.0, 0.5]), np.array([12.0, 0.0, 0.5])
    pr = PairProblem(world, p, q, np.arange(n), np.arange(n, dtype=float))
    lens, coll, ts = BatchEvaluator(world, 1e-12).evaluate_orders([(pr, np.arange(n))])
    expect = rca_batch(p, q, pr.a[None], pr.b[None]).lengths[0]
    assert np.isfinite(lens[0]) and abs(lens[0] - expect) < 1e-12 and len(ts[0]) == n
