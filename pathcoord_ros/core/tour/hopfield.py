"""The Hopfield-Tank network for the travelling salesman problem (the paper's ref. [9]).

Neuron ``V[x, i]`` says "goal x is visited at position i" (m goals, m positions). The
energy of Hopfield and Tank (1985) is

    E = A/2 sum_x sum_i sum_{j!=i} V_xi V_xj            (one position per goal: rows)
      + B/2 sum_i sum_x sum_{y!=x} V_xi V_yi            (one goal per position: columns)
      + C/2 (sum_x sum_i V_xi - n)^2                     (global count; the paper's n = 15)
      + D/2 sum_x sum_{y} sum_i d_xy V_xi (V_y,i+1 + V_y,i-1)   (tour length; i +- 1 mod m)

with the output function V = g(u) = (1 + tanh(u/u0)) / 2 and the dynamics

    du/dt = -u/tau - dE/dV,

integrated here with explicit Euler steps of ``dt``. The paper's parameters
(A = B = 50, C = 20, D = 50, u0 = 0.02, n = 15, tau = 1) are the defaults; ``n`` is
used as given (it is the paper's value for 10 cities, not rescaled with m). Distances
should be scaled to max 1 by the caller (``tsp.solve_tsp`` does so), as in the
original work, so that the penalty weights keep their meaning.

Honesty note: the quantity that the continuous dynamics never increases is not E but
the Lyapunov function

    L = E + (1/tau) sum_xi  integral_{1/2}^{V_xi} g^{-1}(v) dv,
    integral = (u0/2) [V ln V + (1-V) ln(1-V) + ln 2]   (>= 0),

because dL/dt = sum (dE/dV + u/tau) dV/dt = -sum g'(u) (du/dt)^2 <= 0.
``hopfield_lyapunov`` computes it; with a small ``dt`` the Euler iterates follow it
downhill (tested).

The network alone rarely ends in a valid permutation (measured: 0-15 % of runs at
8-12 cities with the paper's parameters, 0 % at 20 and more); ``tsp.py`` repairs and
polishes its output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import expit

from ..base.config import Config
from ..base.errors import InputError
from ..base.termination import NEVER, Termination

__all__ = [
    "HopfieldResult",
    "hopfield_energy",
    "hopfield_gradient",
    "hopfield_lyapunov",
    "hopfield_run",
    "is_permutation_matrix",
]


@dataclass(frozen=True)
class HopfieldConfig(Config):
    """The Hopfield-Tank network's parameters (the paper's A=B=50, C=20, D=50, u0=0.02,
    n=15, tau=1) and its integration (step, steps, restarts, seed)."""

    SECTION = "hopfield"
    A: float = 50.0
    B: float = 50.0
    C: float = 20.0
    D: float = 50.0
    u0: float = 0.02
    n: float = 15.0
    tau: float = 1.0
    dt: float = 1e-5
    steps: int = 1000
    restarts: int = 8
    seed: int = 0


@dataclass
class HopfieldResult:
    """Outcome of one batch of Hopfield runs.

    ``V`` (R, m, m): final outputs per restart (``V[r, x, i]``: goal x at position i).
    ``valid`` (R,): the state is a strict permutation matrix (each row and each column has
    exactly one neuron above 1/2). ``energy`` (R,): E of the final state. ``steps``: Euler
    steps taken (the longest restart). ``best_restart``: among valid restarts the one with
    the shortest decoded tour, else the one with the lowest energy. ``converged`` (R,):
    the restart stopped because its outputs stopped moving (not by the step cap or the
    deadline). ``energy_trace``/``lyapunov_trace`` (steps + 1, R): E and L at every step,
    only with ``record_energy=True``. ``deadline_hit``: the run was cut short by the
    deadline.
    """

    V: np.ndarray
    valid: np.ndarray
    energy: np.ndarray
    steps: int
    best_restart: int
    converged: np.ndarray
    energy_trace: np.ndarray | None = None
    lyapunov_trace: np.ndarray | None = None
    deadline_hit: bool = False


def _check_D(D: np.ndarray) -> np.ndarray:
    D = np.asarray(D, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1] or D.shape[0] < 1:
        raise InputError(f"distance matrix must be square and non-empty, got shape {D.shape}")
    if not np.all(np.isfinite(D)):
        raise InputError("Hopfield network needs finite distances (replace unreachable pairs first)")
    return D


def _as_batch(V: np.ndarray) -> tuple[np.ndarray, bool]:
    V = np.asarray(V, dtype=float)
    if V.ndim == 2:
        return V[None], True
    return V, False


def _neighbour_field(V: np.ndarray, D: np.ndarray) -> np.ndarray:
    """sum_y d_xy (V_y,i+1 + V_y,i-1) for every (r, x, i), positions cyclic."""
    DV = np.matmul(D, V)  # DV[r, x, i] = sum_y d_xy V[r, y, i]
    return np.roll(DV, -1, axis=2) + np.roll(DV, 1, axis=2)


def hopfield_energy(V: np.ndarray, D: np.ndarray, A: float, B: float, C: float, Dw: float,
                    n: float) -> np.ndarray:
    """Hopfield-Tank energy E of ``V`` ((m, m) or a batch (R, m, m)); returns (R,) (or a scalar
    array for one state). ``Dw`` is the paper's D (tour-length weight)."""
    Vb, single = _as_batch(V)
    D = np.asarray(D, dtype=float)
    sq = (Vb * Vb)
    rows = Vb.sum(axis=2)  # (R, m) per goal
    cols = Vb.sum(axis=1)  # (R, m) per position
    e_a = 0.5 * A * ((rows ** 2).sum(axis=1) - sq.sum(axis=(1, 2)))
    e_b = 0.5 * B * ((cols ** 2).sum(axis=1) - sq.sum(axis=(1, 2)))
    e_c = 0.5 * C * (Vb.sum(axis=(1, 2)) - n) ** 2
    e_d = 0.5 * Dw * (Vb * _neighbour_field(Vb, D)).sum(axis=(1, 2))
    e = e_a + e_b + e_c + e_d
    return e[0] if single else e


def hopfield_gradient(V: np.ndarray, D: np.ndarray, A: float, B: float, C: float, Dw: float,
                      n: float) -> np.ndarray:
    """dE/dV of ``hopfield_energy`` (same shape as ``V``); D must be symmetric.

    dE/dV_xi = A sum_{j!=i} V_xj + B sum_{y!=x} V_yi + C (sum V - n)
               + D sum_y d_xy (V_y,i+1 + V_y,i-1).
    """
    Vb, single = _as_batch(V)
    g = _grad(Vb, np.asarray(D, dtype=float), A, B, C, Dw, n)
    return g[0] if single else g


def _grad(V: np.ndarray, D: np.ndarray, A: float, B: float, C: float, Dw: float, n: float,
          field: np.ndarray | None = None) -> np.ndarray:
    if field is None:
        field = _neighbour_field(V, D)
    rows = V.sum(axis=2, keepdims=True)
    cols = V.sum(axis=1, keepdims=True)
    tot = V.sum(axis=(1, 2), keepdims=True)
    return A * (rows - V) + B * (cols - V) + C * (tot - n) + Dw * field


def _integral_term(u: np.ndarray, u0: float) -> np.ndarray:
    """sum over neurons of int_{1/2}^{g(u)} g^{-1}(v) dv, computed from u (accurate near 0 and 1).

    With x = 2u/u0: V = expit(x), ln V = -softplus(-x), ln(1-V) = -softplus(x).
    """
    x = 2.0 * u / u0
    V = expit(x)
    W = expit(-x)  # 1 - V without cancellation
    val = -(V * np.logaddexp(0.0, -x) + W * np.logaddexp(0.0, x)) + math.log(2.0)
    return 0.5 * u0 * val.sum(axis=(1, 2))


def hopfield_lyapunov(V: np.ndarray, D: np.ndarray, A: float, B: float, C: float, Dw: float,
                      n: float, u0: float, tau: float, u: np.ndarray | None = None) -> np.ndarray:
    """The continuous network's Lyapunov function L = E + (1/tau) sum int_{1/2}^V g^{-1}(v) dv.

    Pass the internal potentials ``u`` (same shape as V) for an accurate integral term near
    saturated outputs; otherwise it is computed from V (clipped into (0, 1)).
    """
    Vb, single = _as_batch(V)
    if u is None:
        Vc = np.clip(Vb, 1e-300, 1.0 - 1e-16)
        ub = 0.5 * u0 * np.log(Vc / (1.0 - Vc))
    else:
        ub, _ = _as_batch(u)
    lyap = hopfield_energy(Vb, D, A, B, C, Dw, n) + _integral_term(ub, u0) / tau
    return lyap[0] if single else lyap


def is_permutation_matrix(V: np.ndarray) -> np.ndarray:
    """Strict validity: every row and every column has exactly one output above 1/2.

    Works on (m, m) (returns a bool) or (R, m, m) (returns (R,) bool)."""
    Vb, single = _as_batch(V)
    on = Vb > 0.5
    ok = np.all(on.sum(axis=2) == 1, axis=1) & np.all(on.sum(axis=1) == 1, axis=1)
    return bool(ok[0]) if single else ok


#: Euler steps per compiled call of :func:`hopfield_run` (the stop condition between calls).
_CHUNK = 25


@njit(cache=True, nogil=True)
def _euler_steps(u, V, D, A, B, C, Dw, n, u0, tau, dt, tol, active, converged, nsteps):
    """Up to ``nsteps`` Euler steps of the batch (``u``, ``V``: (R, m, m), in place) of the
    network :func:`hopfield_gradient` describes, each active restart until no output moves
    more than ``tol`` in a step (then marked ``converged``, no longer ``active``). Returns the
    steps taken (fewer once every restart has converged). The same step as the numpy
    numpy steps it replaced, without their per-step array overhead (8 goals: 0.17 ms a
    step there)."""
    R, m, _ = u.shape
    rows = np.empty(m)
    cols = np.empty(m)
    for s in range(nsteps):
        left = 0
        for r in range(R):
            if not active[r]:
                continue
            Vr = V[r]
            DV = np.dot(D, Vr)                  # DV[x, i] = sum_y d_xy V[y, i]
            tot = 0.0
            for x in range(m):
                rows[x] = 0.0
            for i in range(m):
                cols[i] = 0.0
            for x in range(m):
                for i in range(m):
                    rows[x] += Vr[x, i]
                    cols[i] += Vr[x, i]
                    tot += Vr[x, i]
            moved = 0.0
            for x in range(m):
                for i in range(m):
                    v = Vr[x, i]
                    g = (A * (rows[x] - v) + B * (cols[i] - v) + C * (tot - n)
                         + Dw * (DV[x, (i + 1) % m] + DV[x, (i - 1) % m]))
                    ui = u[r, x, i] + dt * (-u[r, x, i] / tau - g)
                    u[r, x, i] = ui
                    vn = 1.0 / (1.0 + np.exp(-2.0 * ui / u0))
                    moved = max(moved, abs(vn - v))
                    Vr[x, i] = vn
            if moved < tol:
                active[r] = False
                converged[r] = True
            else:
                left += 1
        if left == 0:
            return s + 1
    return nsteps


def hopfield_run(D: np.ndarray, *, A: float = 50.0, B: float = 50.0, C: float = 20.0,
                 Dw: float = 50.0, u0: float = 0.02, n: float = 15.0, tau: float = 1.0,
                 dt: float = 1e-5, steps: int = 1000, restarts: int = 8, seed: int = 0,
                 stop: Termination = NEVER, record_energy: bool = False,
                 tol: float = 1e-7) -> HopfieldResult:
    """Run ``restarts`` Hopfield-Tank networks on distance matrix ``D`` in one numpy batch.

    Initial potentials are Hopfield and Tank's: u = u00 + noise with u00 = -(u0/2) ln(m-1)
    (so that sum V = m at the start) and noise uniform in +-0.1 u0, drawn from
    ``numpy.random.default_rng(seed)`` (same seed, same run). Each restart stops when no
    output moves more than ``tol`` in one step (converged), at ``steps`` steps, or when
    ``time.monotonic()`` passes ``deadline``. ``D`` is used as given (scale it to max 1
    first; it is symmetrised); ``Dw`` is the paper's D.
    """
    D = _check_D(D)
    D = 0.5 * (D + D.T)
    m = D.shape[0]
    if restarts < 1 or steps < 0:
        raise InputError(f"hopfield_run needs restarts >= 1 and steps >= 0 (got {restarts}, {steps})")
    if u0 <= 0 or tau <= 0 or dt <= 0:
        raise InputError("hopfield_run needs u0, tau and dt > 0")
    rng = np.random.default_rng(seed)
    u00 = -0.5 * u0 * math.log(m - 1) if m > 1 else 0.0
    u = u00 + rng.uniform(-0.1 * u0, 0.1 * u0, size=(restarts, m, m))
    V = expit(2.0 * u / u0)  # = (1 + tanh(u/u0)) / 2
    active = np.ones(restarts, dtype=bool)
    converged = np.zeros(restarts, dtype=bool)
    e_trace: list[np.ndarray] = []
    l_trace: list[np.ndarray] = []
    taken = 0
    deadline_hit = False
    # compiled steps, _CHUNK a call with the stop condition between calls (one a call when
    # the energies are recorded: they are taken before each step)
    Dc = np.ascontiguousarray(D)
    chunk = 1 if record_energy else _CHUNK
    while taken < steps and active.any():
        if stop.should_stop():
            deadline_hit = True
            break
        if record_energy:
            e = _energy_from_field(V, _neighbour_field(V, D), A, B, C, Dw, n)
            e_trace.append(e)
            l_trace.append(e + _integral_term(u, u0) / tau)
        taken += _euler_steps(u, V, Dc, A, B, C, Dw, n, u0, tau, dt, tol, active, converged,
                              min(chunk, steps - taken))
    energy = hopfield_energy(V, D, A, B, C, Dw, n)
    if record_energy:
        e_trace.append(energy)
        l_trace.append(energy + _integral_term(u, u0) / tau)
    valid = is_permutation_matrix(V)
    if valid.any():
        lengths = np.full(restarts, np.inf)
        for r in np.flatnonzero(valid):
            order = np.argmax(V[r], axis=0)  # goal at each position
            lengths[r] = D[order, np.roll(order, -1)].sum()
        best = int(np.argmin(lengths))
    else:
        best = int(np.argmin(energy))
    return HopfieldResult(
        V=V, valid=valid, energy=energy, steps=taken, best_restart=best, converged=converged,
        energy_trace=np.array(e_trace) if record_energy else None,
        lyapunov_trace=np.array(l_trace) if record_energy else None,
        deadline_hit=deadline_hit,
    )


def _energy_from_field(V: np.ndarray, field: np.ndarray, A: float, B: float, C: float, Dw: float,
                       n: float) -> np.ndarray:
    sq = (V * V).sum(axis=(1, 2))
    rows = V.sum(axis=2)
    cols = V.sum(axis=1)
    return (0.5 * A * ((rows ** 2).sum(axis=1) - sq) + 0.5 * B * ((cols ** 2).sum(axis=1) - sq)
            + 0.5 * C * (V.sum(axis=(1, 2)) - n) ** 2 + 0.5 * Dw * (V * field).sum(axis=(1, 2)))
