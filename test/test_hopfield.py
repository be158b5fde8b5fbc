"""The Hopfield-Tank network: its energy, its gradient, its Lyapunov function, its decoding."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pathcoord_ros.core.base.errors import InputError
from pathcoord_ros.core.base.termination import Termination
from pathcoord_ros.core.tour.hopfield import (
    hopfield_energy,
    hopfield_gradient,
    hopfield_lyapunov,
    hopfield_run,
    is_permutation_matrix,
)

PAPER = dict(A=50.0, B=50.0, C=20.0, Dw=50.0, n=15.0)


def _cities(m: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = rng.random((m, 2))
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    return D / D.max()


def _energy_by_definition(V: np.ndarray, D: np.ndarray, A, B, C, Dw, n) -> float:
    """Hopfield and Tank's energy written out with explicit sums (independent of the code)."""
    m = V.shape[0]
    e = 0.0
    for x in range(m):
        for i in range(m):
            for j in range(m):
                if j != i:
                    e += 0.5 * A * V[x, i] * V[x, j]
    for i in range(m):
        for x in range(m):
            for y in range(m):
                if y != x:
                    e += 0.5 * B * V[x, i] * V[y, i]
    e += 0.5 * C * (V.sum() - n) ** 2
    for x in range(m):
        for y in range(m):
            if y != x:
                for i in range(m):
                    e += 0.5 * Dw * D[x, y] * V[x, i] * (V[y, (i + 1) % m] + V[y, (i - 1) % m])
    return e


def test_energy_matches_the_textbook_sums():
    rng = np.random.default_rng(3)
    D = _cities(5, 1)
    V = rng.random((5, 5))
    assert hopfield_energy(V, D, **PAPER) == pytest.approx(_energy_by_definition(V, D, **PAPER),
                                                           rel=1e-12)
    batch = rng.random((3, 5, 5))
    e = hopfield_energy(batch, D, **PAPER)
    assert e.shape == (3,)
    for r in range(3):
        assert e[r] == pytest.approx(_energy_by_definition(batch[r], D, **PAPER), rel=1e-12)


def test_gradient_is_the_derivative_of_the_energy():
    rng = np.random.default_rng(4)
    D = _cities(6, 2)
    V = rng.random((6, 6))
    g = hopfield_gradient(V, D, **PAPER)
    h = 1e-6
    num = np.zeros_like(V)
    for x in range(6):
        for i in range(6):
            Vp, Vm = V.copy(), V.copy()
            Vp[x, i] += h
            Vm[x, i] -= h
            num[x, i] = (hopfield_energy(Vp, D, **PAPER) - hopfield_energy(Vm, D, **PAPER)) / (2 * h)
    np.testing.assert_allclose(g, num, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("m,seed", [(5, 0), (8, 1), (10, 2)])
def test_lyapunov_function_never_increases_with_a_small_step(m, seed):
    """L = E + (1/tau) sum int g^-1 is the continuous model's Lyapunov function; with a small
    Euler step it must go down at every step (not only overall)."""
    D = _cities(m, seed)
    res = hopfield_run(D, dt=1e-6, steps=1500, restarts=3, seed=seed, record_energy=True)
    L = res.lyapunov_trace
    assert L.shape == (res.steps + 1, 3)
    dL = np.diff(L, axis=0)
    scale = np.abs(L).max()
    assert dL.max() <= 1e-12 * scale, f"Lyapunov function rose by {dL.max()}"
    assert (L[0] - L[-1]).min() > 1e-3 * scale  # and it really moved
    # the recorded trace is the same quantity as the public function
    np.testing.assert_allclose(
        res.lyapunov_trace[-1],
        hopfield_lyapunov(res.V, D, **PAPER, u0=0.02, tau=1.0), rtol=1e-6)
    np.testing.assert_allclose(res.energy_trace[-1], res.energy, rtol=1e-12)


def test_lyapunov_integral_term_is_what_separates_it_from_the_energy():
    D = _cities(6, 5)
    res = hopfield_run(D, dt=1e-6, steps=200, restarts=2, seed=1, record_energy=True)
    gap = res.lyapunov_trace - res.energy_trace
    # (u0/2)[V ln V + (1-V) ln(1-V) + ln 2] / tau summed: non-negative, at most m^2 u0 ln2 / 2
    assert np.all(gap >= -1e-12)
    assert np.all(gap <= 36 * 0.02 * np.log(2) / 2 + 1e-12)
    V = res.V[0]
    direct = 0.5 * 0.02 * np.sum(V * np.log(V) + (1 - V) * np.log(1 - V) + np.log(2))
    assert gap[-1, 0] == pytest.approx(direct, rel=1e-6, abs=1e-12)


def test_same_seed_same_run_other_seed_other_run():
    D = _cities(7, 3)
    a = hopfield_run(D, steps=300, restarts=4, seed=11)
    b = hopfield_run(D, steps=300, restarts=4, seed=11)
    c = hopfield_run(D, steps=300, restarts=4, seed=12)
    np.testing.assert_array_equal(a.V, b.V)
    np.testing.assert_array_equal(a.valid, b.valid)
    assert a.best_restart == b.best_restart
    assert not np.array_equal(a.V, c.V)


def test_result_shapes_and_ranges():
    D = _cities(6, 4)
    res = hopfield_run(D, steps=100, restarts=5, seed=0)
    assert res.V.shape == (5, 6, 6)
    assert res.valid.shape == res.energy.shape == res.converged.shape == (5,)
    assert 0 <= res.best_restart < 5
    assert np.all((res.V >= 0) & (res.V <= 1))
    assert res.steps <= 100


def test_valid_flag_is_a_strict_permutation_check():
    P = np.eye(5)[[2, 0, 4, 1, 3]]
    assert is_permutation_matrix(P)
    assert not is_permutation_matrix(np.ones((5, 5)) * 0.4)
    Q = P.copy()
    Q[0, 0] = 0.9  # two outputs on in one row
    assert not is_permutation_matrix(Q)
    Q = P.copy()
    Q[np.nonzero(P[:, 0])[0][0], 0] = 0.49  # a column without any output on
    assert not is_permutation_matrix(Q)
    D = _cities(8, 1)
    res = hopfield_run(D, dt=1e-4, steps=3000, restarts=16, seed=3, n=12.0)
    assert 0 < res.valid.sum() < 16  # both kinds of final state occur here
    for r in range(16):
        on = res.V[r] > 0.5
        expect = bool(np.all(on.sum(0) == 1) and np.all(on.sum(1) == 1))
        assert res.valid[r] == expect


def test_best_restart_is_the_shortest_valid_one():
    D = _cities(6, 1)
    res = hopfield_run(D, dt=1e-4, steps=3000, restarts=16, seed=3, n=9.0)
    assert res.valid.sum() >= 2
    lengths = {}
    for r in np.flatnonzero(res.valid):
        order = res.V[r].argmax(axis=0)
        lengths[r] = D[order, np.roll(order, -1)].sum()
    assert res.best_restart in lengths
    assert lengths[res.best_restart] == pytest.approx(min(lengths.values()))


def test_stops_on_convergence_before_the_cap():
    D = _cities(6, 8)
    res = hopfield_run(D, dt=1e-4, steps=20000, restarts=2, seed=0, tol=1e-6)
    assert res.converged.all()
    assert res.steps < 20000


def test_deadline_in_the_past_stops_at_once():
    D = _cities(10, 9)
    res = hopfield_run(D, steps=100000, restarts=2, stop=Termination.at(time.monotonic() - 1.0))
    assert res.deadline_hit
    assert res.steps == 0
    assert res.V.shape == (2, 10, 10)


def test_parameters_are_used():
    """Each weight changes the run (they are not silently ignored)."""
    D = _cities(6, 10)
    base = hopfield_run(D, steps=200, restarts=1, seed=0).V
    for key, value in [("A", 10.0), ("B", 10.0), ("C", 5.0), ("Dw", 5.0), ("u0", 0.05),
                       ("n", 6.0), ("tau", 0.5), ("dt", 2e-5)]:
        other = hopfield_run(D, steps=200, restarts=1, seed=0, **{key: value}).V
        assert not np.allclose(base, other), key


def test_bad_input_is_rejected():
    with pytest.raises(InputError):
        hopfield_run(np.ones((3, 4)))
    D = _cities(4, 0)
    D[0, 1] = np.inf
    with pytest.raises(InputError):
        hopfield_run(D)


def test_energy_alone_is_not_the_lyapunov_function():
    """With the penalty weights off, the leak -u/tau drives V from 1/m towards 1/2, so the
    tour-length energy E rises; L (with the integral term) still falls at every step."""
    D = _cities(6, 12)
    res = hopfield_run(D, A=0.0, B=0.0, C=0.0, Dw=1e-3, n=0.0, dt=1e-2, steps=500, restarts=2,
                       seed=0, record_energy=True)
    E, L = res.energy_trace, res.lyapunov_trace
    assert np.diff(E, axis=0).max() > 0  # E goes up ...
    assert E[-1].min() > E[0].max()
    assert np.diff(L, axis=0).max() <= 1e-12 * np.abs(L).max()  # ... L never does


@pytest.mark.parametrize("m", [1, 2, 3])
def test_tiny_networks_run(m):
    D = _cities(m, 0) if m > 1 else np.zeros((1, 1))
    res = hopfield_run(D, steps=50, restarts=2)
    assert res.V.shape == (2, m, m)
    assert np.all(np.isfinite(res.V)) and np.all(np.isfinite(res.energy))
