"""The TSP stage: exact solver, repair, local searches, the default pipeline on the scenes."""

from __future__ import annotations

import itertools
import json
import time

import numpy as np
import pytest
from common import SCENES

from pathcoord_ros.core.base.errors import InputError
from pathcoord_ros.core.base.params import Params
from pathcoord_ros.core.base.termination import Termination
from pathcoord_ros.core.tour.tsp import (
    greedy_tour,
    held_karp,
    held_karp_open,
    nearest_neighbour,
    open_length,
    or_opt,
    polish,
    repair_assignment,
    solve_tsp,
    tour_length,
    two_opt,
)

REFS = sorted(SCENES.glob("*.ref.json"))


def _euclid(m: int, seed: int, dim: int = 2) -> np.ndarray:
    X = np.random.default_rng(seed).random((m, dim)) * 10
    return np.linalg.norm(X[:, None] - X[None], axis=2)


def _brute(D: np.ndarray) -> float:
    m = len(D)
    return min(tour_length(D, (0,) + p) for p in itertools.permutations(range(1, m)))


def _is_perm(order, m):
    return sorted(order) == list(range(m))


def test_tour_length_closes_the_cycle():
    D = np.array([[0, 1, 5, 2], [1, 0, 3, 7], [5, 3, 0, 4], [2, 7, 4, 0]], float)
    assert tour_length(D, [0, 1, 2, 3]) == 1 + 3 + 4 + 2
    assert tour_length(D, [0, 2, 1, 3]) == 5 + 3 + 7 + 2
    assert tour_length(D, [3]) == 0.0


@pytest.mark.parametrize("m", [2, 3, 4, 5, 6, 7, 8])
def test_held_karp_equals_brute_force(m):
    for seed in range(3):
        D = _euclid(m, seed)
        order, length = held_karp(D)
        assert _is_perm(order, m) and order[0] == 0
        assert length == pytest.approx(tour_length(D, order))
        assert length == pytest.approx(_brute(D))


def test_held_karp_on_an_asymmetric_matrix():
    D = np.random.default_rng(5).random((7, 7)) * 10
    np.fill_diagonal(D, 0)
    order, length = held_karp(D)
    assert length == pytest.approx(_brute(D))
    assert length == pytest.approx(tour_length(D, order))


def test_held_karp_limit():
    held_karp(_euclid(13, 0))
    with pytest.raises(InputError):
        held_karp(_euclid(14, 0))


def test_repair_assignment():
    perm = [3, 0, 4, 1, 2]  # goal at each position
    V = np.zeros((5, 5))
    V[perm, range(5)] = 1.0
    assert repair_assignment(V) == perm
    rng = np.random.default_rng(0)
    for _ in range(20):
        W = rng.random((7, 7))
        order = repair_assignment(W)
        assert _is_perm(order, 7)
        # it maximises sum V[goal, position] over all permutations
        best = max(sum(W[p[i], i] for i in range(7)) for p in itertools.permutations(range(7)))
        assert sum(W[order[i], i] for i in range(7)) == pytest.approx(best)


def test_nearest_neighbour():
    D = _euclid(30, 1)
    o = nearest_neighbour(D, first=4)
    assert _is_perm(o, 30) and o[0] == 4
    for k in range(1, 29):  # each step goes to the nearest unvisited node
        left = [x for x in range(30) if x not in o[:k]]
        assert D[o[k - 1], o[k]] == pytest.approx(min(D[o[k - 1], x] for x in left))


def _no_improving_2opt(D, order):
    m = len(order)
    for i in range(m - 1):
        for j in range(i + 2, m if i > 0 else m - 1):
            a, b, c, d = order[i], order[i + 1], order[j], order[(j + 1) % m]
            if D[a, c] + D[b, d] < D[a, b] + D[c, d] - 1e-9:
                return False
    return True


def _no_improving_oropt(D, order, max_seg=3):
    """No segment of 1..max_seg nodes can be moved elsewhere (either way round) to gain."""
    m = len(order)
    base = tour_length(D, order)
    for L in range(1, max_seg + 1):
        for i in range(m):
            seg = [order[(i + k) % m] for k in range(L)]
            rest = [x for x in order if x not in seg]
            for j in range(len(rest)):
                if rest[j] == order[(i - 1) % m]:
                    continue  # back into its own place (reversed: a 2-opt move, not Or-opt)
                for s in (seg, seg[::-1]):
                    new = rest[: j + 1] + s + rest[j + 1:]
                    if tour_length(D, new) < base - 1e-9:
                        return False
    return True


@pytest.mark.parametrize("seed", range(4))
def test_two_opt_reaches_a_2opt_local_optimum(seed):
    D = _euclid(25, seed)
    start = list(np.random.default_rng(seed).permutation(25))
    out = two_opt(D, start)
    assert _is_perm(out, 25)
    assert tour_length(D, out) < tour_length(D, start)
    assert _no_improving_2opt(D, out)


@pytest.mark.parametrize("seed", range(3))
def test_or_opt_exact_reaches_an_oropt_local_optimum(seed):
    D = _euclid(16, seed)
    start = list(np.random.default_rng(seed).permutation(16))
    out = or_opt(D, start, exact=True)
    assert _is_perm(out, 16)
    assert tour_length(D, out) < tour_length(D, start)
    assert _no_improving_oropt(D, out)


@pytest.mark.parametrize("method", ["none", "2opt", "oropt", "or3", "lk"])
def test_polish_methods_return_valid_tours_never_longer(method):
    for seed in range(3):
        D = _euclid(40, seed)
        start = list(np.random.default_rng(seed).permutation(40))
        out = polish(D, start, method, seed=seed)
        assert _is_perm(out, 40)
        assert tour_length(D, out) <= tour_length(D, start) + 1e-9
        if method == "none":
            assert out == start


def test_polish_stronger_methods_do_better_on_average():
    totals = {k: 0.0 for k in ("none", "2opt", "oropt", "or3", "lk")}
    for seed in range(5):
        D = _euclid(60, seed)
        start = list(np.random.default_rng(seed).permutation(60))
        for k in totals:
            totals[k] += tour_length(D, polish(D, start, k, seed=0))
    assert totals["none"] > totals["2opt"] > totals["oropt"] > totals["or3"] >= totals["lk"] - 1e-9


@pytest.mark.parametrize("method", ["or3", "lk"])
@pytest.mark.parametrize("m", [5, 6, 7, 9, 12])
def test_iterated_search_finds_the_optimum_of_small_instances(m, method):
    for seed in range(6):
        D = _euclid(m, 100 + seed, dim=3)
        start = list(np.random.default_rng(seed).permutation(m))
        out = polish(D, start, method, seed=seed)
        assert tour_length(D, out) == pytest.approx(held_karp(D)[1], rel=1e-9)


@pytest.mark.parametrize("name", ["berlin52", "eil76", "kroA100"])
def test_lk_reaches_the_tsplib_optimum(name):
    """The Lin-Kernighan polish from the greedy tour ends at TSPLIB's optimum (its own
    rounding), for three seeds; the move is exercised on instances with known answers."""
    from common import TSPLIB, load_reference

    tsplib = load_reference("tsplib", package="bench")
    D = tsplib.read_tsp(TSPLIB / f"{name}.tsp").D
    best = tsplib.read_best_solutions(TSPLIB / "bestSolutions.txt")[name]
    start = greedy_tour(D)
    for seed in range(3):
        assert tour_length(D, polish(D, start, "lk", seed=seed)) == pytest.approx(best)


def test_bad_order_is_rejected():
    D = _euclid(6, 0)
    with pytest.raises(InputError):
        polish(D, [0, 1, 2, 3, 4, 4])
    with pytest.raises(InputError):
        polish(D, [0, 1, 2, 3, 4], "or3")
    with pytest.raises(InputError):
        polish(D, list(range(6)), "bogus")


# ------------------------------------------------------------------ the pipeline


@pytest.mark.parametrize("ref", [p for p in REFS if len(json.loads(p.read_text())["pair_lengths"]) <= 12],
                         ids=lambda p: p.name.split(".")[0])
def test_default_pipeline_within_half_a_percent_on_every_scene(ref):
    data = json.loads(ref.read_text())
    D = np.array(data["pair_lengths"], dtype=float)
    m = len(D)
    opt_order, opt = held_karp(D)
    assert opt == pytest.approx(data["opt_tour_length"], rel=1e-9)
    res = solve_tsp(D, Params())
    assert _is_perm(res.order, m) and res.order[0] == 0
    assert res.length == pytest.approx(tour_length(D, res.order))
    assert res.length <= 1.005 * opt
    st = res.stages
    if m > 3:
        assert st["solver"] == "hopfield"
        assert st["repaired_length"] >= st["polished_length"] - 1e-9
        assert st["polished_length"] == pytest.approx(res.length)
        assert 0.0 <= st["raw_valid_fraction"] <= 1.0
        assert (st["raw_length"] is None) == (not st["raw_valid"])


@pytest.mark.parametrize("ref", REFS[:3], ids=lambda p: p.name.split(".")[0])
def test_textbook_network_without_polish_still_gives_a_valid_tour(ref):
    D = np.array(json.loads(ref.read_text())["pair_lengths"], dtype=float)
    res = solve_tsp(D, Params({"tsp.polish": "none"}))
    assert _is_perm(res.order, len(D))
    assert res.length == pytest.approx(res.stages["repaired_length"])


def test_stages_report_the_contributions():
    D = _euclid(10, 3)
    res = solve_tsp(D, Params())
    st = res.stages
    for key in ("solver", "raw_length", "raw_valid", "raw_valid_fraction", "repaired_length",
                "polished_length", "time_s"):
        assert key in st
    assert {"hopfield", "repair", "polish"} <= set(st["time_s"])
    assert st["hopfield_restarts"] == 8 and st["hopfield_steps"] <= 1000
    if st["raw_valid"]:
        assert st["raw_length"] == pytest.approx(st["repaired_length"])


def test_same_seed_same_tour():
    """Deterministic for a seed while the network's wall-clock cap (tsp.hopfield_max_time)
    does not cut it: on a loaded machine the cap stops it at a load-dependent step."""
    D = _euclid(40, 7)
    p = {"hopfield.seed": 5, "tsp.hopfield_max_time": 1e6}
    a = solve_tsp(D, Params(p))
    b = solve_tsp(D, Params(p))
    assert a.order == b.order and a.length == b.length
    assert a.stages["repaired_length"] == b.stages["repaired_length"]


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_tiny_instances(m):
    D = _euclid(m, 0)
    for first in range(m):
        res = solve_tsp(D, Params(), first=first)
        assert _is_perm(res.order, m) and res.order[0] == first
        assert res.length == pytest.approx(held_karp(D)[1])


def test_first_and_canonical_direction():
    D = _euclid(15, 2)
    a = solve_tsp(D, Params(), first=0)
    b = solve_tsp(D, Params(), first=6)
    assert b.order[0] == 6
    assert b.order[1] < b.order[-1] and a.order[1] < a.order[-1]
    assert a.length == pytest.approx(b.length)


@pytest.mark.parametrize("solver", ["held_karp", "nearest", "hopfield"])
def test_solver_choices(solver):
    D = _euclid(11, 4, dim=3)
    res = solve_tsp(D, Params({"tsp.solver": solver}))
    assert _is_perm(res.order, 11)
    assert res.stages["solver"] == solver
    assert res.length <= 1.005 * held_karp(D)[1]


def test_exact_below_switches_to_held_karp():
    D = _euclid(9, 5)
    res = solve_tsp(D, Params({"tsp.exact_below": 9}))
    assert res.stages["solver"] == "held_karp"
    assert res.length == pytest.approx(held_karp(D)[1])
    assert solve_tsp(D, Params({"tsp.exact_below": 8})).stages["solver"] == "hopfield"


def test_never_chooses_an_unreachable_pair_when_a_finite_tour_exists():
    """Points on a circle; only pairs up to 2 steps apart are reachable. The circle itself is
    the only kind of finite tour, and every inf pair is far shorter than its detour."""
    for m in (10, 30, 60):
        ang = np.linspace(0, 2 * np.pi, m, endpoint=False)
        perm = np.random.default_rng(m).permutation(m)  # hide the structure from the indices
        X = np.c_[np.cos(ang), np.sin(ang)][perm]
        D = np.linalg.norm(X[:, None] - X[None], axis=2)
        ring = np.empty(m, int)
        ring[perm] = np.arange(m)
        gap = np.abs(ring[:, None] - ring[None, :])
        gap = np.minimum(gap, m - gap)
        D[gap > 2] = np.inf
        res = solve_tsp(D, Params())
        assert np.isfinite(res.length), m
        assert _is_perm(res.order, m)


def test_no_finite_tour_gives_an_infinite_length_not_an_error():
    D = _euclid(8, 1)
    D[:4, 4:] = D[4:, :4] = np.inf  # two groups
    res = solve_tsp(D, Params())
    assert _is_perm(res.order, 8)
    assert res.length == np.inf


def test_deadline_passed_still_returns_a_valid_tour():
    D = _euclid(120, 3)
    t0 = time.perf_counter()
    res = solve_tsp(D, Params(), stop=Termination.at(time.monotonic() - 1.0))
    assert time.perf_counter() - t0 < 30  # bounded, not a timing assertion on the method
    assert _is_perm(res.order, 120)
    assert res.stages["deadline_hit"]
    assert res.length == pytest.approx(tour_length(D, res.order))


def test_large_instance_is_bounded_and_good():
    D = _euclid(200, 11)
    res = solve_tsp(D, Params())
    assert _is_perm(res.order, 200)
    assert res.stages["hopfield_restarts"] == 1 and res.stages["hopfield_steps"] < 1000
    # far better than the repaired network alone, and no 2-opt move left
    assert res.length < 0.5 * res.stages["repaired_length"]
    assert _no_improving_2opt(D, res.order)


def test_bad_matrices_are_rejected():
    with pytest.raises(InputError):
        solve_tsp(np.ones((3, 4)), Params())
    D = _euclid(5, 0)
    D[1, 2] = np.nan
    with pytest.raises(InputError):
        solve_tsp(D, Params())
    with pytest.raises(InputError):
        solve_tsp(_euclid(5, 0), Params(), first=5)


# ------------------------------------------------------------------ open tours

def _brute_open(D: np.ndarray, first: int | None) -> float:
    m = len(D)
    if first is None:
        return min(open_length(D, p) for p in itertools.permutations(range(m)))
    rest = [x for x in range(m) if x != first]
    return min(open_length(D, (first,) + p) for p in itertools.permutations(rest))


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5, 6, 7])
def test_held_karp_open_equals_brute_force(m):
    for seed in range(3):
        D = _euclid(m, seed)
        for first in (None, 0, m - 1):
            order, length = held_karp_open(D, first)
            assert _is_perm(order, m)
            if first is not None:
                assert order[0] == first
            assert length == pytest.approx(open_length(D, order))
            assert length == pytest.approx(_brute_open(D, first))


def _open_refs():
    return [p for p in REFS if len(json.loads(p.read_text())["pair_lengths"]) <= 12]


OPEN_SOLVERS = [{}, {"tsp.solver": "nearest"}, {"tsp.solver": "held_karp"}]
LOCAL_ONLY = [{"tsp.polish": "none"}, {"tsp.polish": "2opt"}, {"tsp.polish": "oropt"}]


@pytest.mark.parametrize("ref", _open_refs(), ids=lambda p: p.name.split(".")[0])
def test_open_tour_is_optimal_and_no_longer_than_closed_minus_return(ref):
    """On every shared scene with n <= 12: the open tour (from goal 0 as the start, and
    with free ends) equals the exact open optimum (Held-Karp over paths) for every solver,
    and is no longer than the closed tour minus its return leg."""
    D = np.array(json.loads(ref.read_text())["pair_lengths"], dtype=float)
    m = len(D)
    closed = solve_tsp(D, Params())
    for first in (0, None):
        _, opt = held_karp_open(D, first)
        for extra in OPEN_SOLVERS:
            res = solve_tsp(D, Params({"tour.open": True, **extra}), first=first)
            assert res.open and res.stages["open"]
            assert _is_perm(res.order, m)
            if first is not None:
                assert res.order[0] == first
            else:
                assert res.order[0] < res.order[-1]
            assert res.length == pytest.approx(open_length(D, res.order), rel=1e-12)
            assert res.length == pytest.approx(opt, rel=1e-9), (first, extra)
            # closed tour minus its return leg (to the first point) and minus its longest leg
            c = closed.order
            assert res.length <= closed.length - D[c[-1], c[0]] + 1e-9
            if first is None:
                legs = [D[a, b] for a, b in zip(c, c[1:] + c[:1])]
                assert res.length <= closed.length - max(legs) + 1e-9
        for extra in LOCAL_ONLY:  # local optima only: a valid open path, no longer than its start
            res = solve_tsp(D, Params({"tour.open": True, **extra}), first=first)
            assert _is_perm(res.order, m) and (first is None or res.order[0] == first)
            assert res.length == pytest.approx(open_length(D, res.order), rel=1e-12)
            assert res.length <= res.stages["repaired_length"] + 1e-9


@pytest.mark.parametrize("m", [5, 9, 13, 40, 150])
def test_open_tour_random_instances(m):
    D = _euclid(m, 30 + m)
    for first in (None, 3):
        res = solve_tsp(D, Params(), first=first, open_tour=True)
        assert _is_perm(res.order, m) and res.open
        if first is not None:
            assert res.order[0] == first
        if m <= 13:
            assert res.length == pytest.approx(held_karp_open(D, first)[1], rel=1e-9)
        closed = solve_tsp(D, Params(), first=3 if first is None else first)
        c = closed.order
        assert res.length <= closed.length - D[c[-1], c[0]] + 1e-9


def test_open_tour_parameter_and_argument():
    D = _euclid(10, 2)
    a = solve_tsp(D, Params({"tour.open": True}), first=None)
    b = solve_tsp(D, Params(), first=None, open_tour=True)
    assert a.order == b.order and a.open and b.open
    c = solve_tsp(D, Params({"tour.open": True}), first=None, open_tour=False)
    assert not c.open and c.order[0] == 0  # closed: first None means node 0


def test_open_tour_unpolished_network_still_starts_at_first():
    for seed in range(4):
        D = _euclid(9, seed)
        res = solve_tsp(D, Params({"tsp.polish": "none", "hopfield.seed": seed}), first=4,
                        open_tour=True)
        assert _is_perm(res.order, 9) and res.order[0] == 4
        assert res.length == pytest.approx(open_length(D, res.order))


def test_open_tour_with_unreachable_pairs_and_deadline():
    D = _euclid(30, 4)
    D[0, 5] = D[5, 0] = D[7, 9] = D[9, 7] = np.inf
    res = solve_tsp(D, Params(), first=0, open_tour=True)
    assert np.isfinite(res.length) and res.order[0] == 0
    late = solve_tsp(_euclid(80, 1), Params(), first=None, open_tour=True,
                     stop=Termination.at(time.monotonic() - 1.0))
    assert _is_perm(late.order, 80) and late.stages["deadline_hit"]


def test_initial_order_warm_start():
    D = _euclid(60, 8)
    cold = solve_tsp(D, Params())
    warm = solve_tsp(D, Params(), initial_order=cold.order[::-1])
    assert warm.stages["initial"] == "given"
    assert _is_perm(warm.order, 60) and warm.order[0] == 0
    assert warm.length <= cold.length + 1e-9  # polish never lengthens its start
    rnd = list(np.random.default_rng(1).permutation(60))
    res = solve_tsp(D, Params(), initial_order=rnd, open_tour=True, first=None)
    assert res.open and _is_perm(res.order, 60)
    assert res.length <= open_length(D, rnd)
    with pytest.raises(InputError):
        solve_tsp(D, Params(), initial_order=[0, 1, 2])


# ------------------------------------------------------------------ the search at size

def test_hopfield_is_skipped_above_its_limit_and_says_so():
    D = _euclid(30, 6)
    res = solve_tsp(D, Params({"tsp.hopfield_max_goals": 20}))
    st = res.stages
    assert st["hopfield"] == "skipped (n=30 > tsp.hopfield_max_goals=20)"
    assert st["initial"] == "greedy" and "hopfield" not in st["time_s"]
    assert _is_perm(res.order, 30) and st["polished_length"] <= st["initial_length"] + 1e-9
    ran = solve_tsp(D, Params({"tsp.hopfield_max_goals": 30})).stages
    assert ran["hopfield"] == "ran" and ran["initial"] == "hopfield"
    assert solve_tsp(D, Params({"tsp.solver": "nearest"})).stages["initial"] == "nearest"
    # open tours too
    op = solve_tsp(D, Params({"tsp.hopfield_max_goals": 20}), first=None, open_tour=True)
    assert op.stages["initial"] == "greedy" and _is_perm(op.order, 30)


def test_hopfield_time_cap_stops_the_network():
    D = _euclid(60, 2)
    st = solve_tsp(D, Params({"tsp.hopfield_max_time": 0.0})).stages
    assert st["hopfield_time_capped"] and not st["deadline_hit"]
    assert st["hopfield_steps"] == 0


def test_greedy_tour_is_a_tour_and_beats_nearest_neighbour_on_average():
    g = n = 0.0
    for seed in range(5):
        D = _euclid(200, 50 + seed)
        o = greedy_tour(D)
        assert _is_perm(o, 200)
        g += tour_length(D, o)
        n += tour_length(D, nearest_neighbour(D))
    assert g < n
    assert greedy_tour(_euclid(3, 0)) == [0, 1, 2]


def test_neighbour_lists_are_the_k_nearest():
    from pathcoord_ros.core.tour.localsearch import neighbour_lists

    D = _euclid(300, 9)
    nb = neighbour_lists(D, 7, block=64)
    Dm = D.copy()
    np.fill_diagonal(Dm, np.inf)
    expect = np.argsort(Dm, axis=1, kind="stable")[:, :7]
    np.testing.assert_array_equal(nb, expect)
    assert neighbour_lists(D[:5, :5], 10).shape == (5, 4)


def test_working_matrix_is_the_input_when_clean_else_one_fixed_copy():
    from pathcoord_ros.core.tour.tsp import _working_matrix, big_m_surrogate

    D = _euclid(300, 3)
    W, big = _working_matrix(D)
    assert W is D and big is None
    A = D.copy()
    A[3, 7] += 1.0  # asymmetric
    A[10, 20] = A[20, 10] = np.inf
    W, big = _working_matrix(A)
    ref, ref_big = big_m_surrogate(A)
    np.testing.assert_array_equal(W, 0.5 * (ref + ref.T))
    assert big == ref_big


def test_the_matrix_is_the_only_n_by_n_object_at_size():
    """A 1000-node solve allocates far less than another m x m float array beside D (numpy
    allocations are traced; no m x m Python lists, no argsort of the whole matrix)."""
    import tracemalloc

    D = _euclid(1000, 4)
    p = Params({"tsp.polish": "oropt"})
    solve_tsp(D, p)  # compile outside the measurement
    tracemalloc.start()
    res = solve_tsp(D, p)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert _is_perm(res.order, 1000)
    assert peak < D.nbytes / 4, peak


def test_large_open_and_closed_instances_are_local_optima():
    D = _euclid(600, 13)
    p = Params({"tsp.kicks": 2000})
    res = solve_tsp(D, p)
    assert res.stages["initial"] == "greedy" and _is_perm(res.order, 600)
    assert res.stages["polish_kicks"] == 2000
    assert _no_improving_2opt(D, res.order)
    op = solve_tsp(D, p, first=5, open_tour=True)
    assert op.order[0] == 5 and _is_perm(op.order, 600)
    assert op.length < 1.02 * res.length  # heuristic at this size: within the search's noise
    # warm-started from the closed tour opened at node 5, it can only improve on it
    closed5 = solve_tsp(D, p, first=5)
    warm = solve_tsp(D, p, first=5, open_tour=True, initial_order=closed5.order)
    assert warm.length <= closed5.length - D[closed5.order[-1], 5] + 1e-9


def _no_improving_open_2opt(D, path, fixed_first):
    """No reversal of a sub-path (a suffix included: the free end moves) shortens the path."""
    m = len(path)
    base = open_length(D, path)
    for i in range(1 if fixed_first else 0, m):
        for j in range(i + 1, m):
            new = path[:i] + path[i:j + 1][::-1] + path[j + 1:]
            if open_length(D, new) < base - 1e-9:
                return False
    return True


def _no_improving_open_oropt(D, path, fixed_first, max_seg=3):
    m = len(path)
    base = open_length(D, path)
    for L in range(1, max_seg + 1):
        for i in range(1 if fixed_first else 0, m - L + 1):
            seg = path[i:i + L]
            rest = path[:i] + path[i + L:]
            for j in range(1 if fixed_first else 0, len(rest) + 1):
                for s in (seg, seg[::-1]):
                    new = rest[:j] + s + rest[j:]
                    if open_length(D, new) < base - 1e-9:
                        return False
    return True


@pytest.mark.parametrize("first", [None, 2])
def test_open_local_searches_reach_open_local_optima(first):
    for seed in range(3):
        D = _euclid(18, 70 + seed)
        start = [int(x) for x in np.random.default_rng(seed).permutation(18)]
        out = two_opt(D, start, open_tour=True, first=first)
        assert _is_perm(out, 18) and (first is None or out[0] == first)
        assert _no_improving_open_2opt(D, out, first is not None)
        out = or_opt(D, start, exact=True, open_tour=True, first=first)
        assert _is_perm(out, 18) and (first is None or out[0] == first)
        assert _no_improving_open_oropt(D, out, first is not None)
        small = D[:12, :12]
        out = polish(small, [x for x in start if x < 12], "or3", seed=seed,
                     open_tour=True, first=first)
        assert open_length(small, out) == pytest.approx(held_karp_open(small, first)[1], rel=1e-9)


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_tiny_warm_starts_open_and_closed(m):
    D = _euclid(m, 1)
    for open_tour, first in ((False, 0), (True, None), (True, m - 1)):
        res = solve_tsp(D, Params(), first=first, open_tour=open_tour, initial_order=list(range(m)))
        assert _is_perm(res.order, m) and (first is None or res.order[0] == first)
        exact = held_karp_open(D, first)[1] if open_tour else held_karp(D)[1]
        assert res.length == pytest.approx(exact)
