"""Tests of pathcoord_ros.core.world.world: stacked arrays and batched segment tests."""

from __future__ import annotations

import numpy as np
import pytest

from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import World

BOX = ConvexPolyhedron.box([2, 1, -3], [8, 3, 5], "box")
PAPER_PATH = np.array(
    [[3, 0.5, 0.5], [2, 1, 1.068013230349866], [2, 3, 2.0841061864951236], [3.5, 4, 3]]
)


def brute_force_blocked(obstacles, P, Q, depth, samples=1001):
    """Reference: sample the segments densely, look for points deeper than ``depth``."""
    s = np.linspace(0.0, 1.0, samples)[:, None, None]
    X = (P[None] + s * (Q - P)[None]).reshape(-1, 3)
    hit = np.zeros(len(P), dtype=bool)
    for o in obstacles:
        hit |= o.contains(X, depth).reshape(samples, len(P)).any(axis=0)
    return hit


def test_stacked_arrays_and_global_vertex_ids() -> None:
    a = ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "a")
    b = ConvexPolyhedron.from_points([[3, 0, 0], [4, 0, 0], [3, 1, 0], [3, 0, 1]], "tet")
    w = World([a, b])
    assert w.facet_normals.shape == (10, 3) and w.facet_owner.tolist() == [0] * 6 + [1] * 4
    assert len(w.edge_a) == 18 and w.edge_owner.tolist() == [0] * 12 + [1] * 6
    assert w.vertex_points.shape == (12, 3)
    assert np.array_equal(w.vertex_points[w.edge_vertex_ids[:, 0]], w.edge_a)
    assert np.array_equal(w.vertex_points[w.edge_vertex_ids[:, 1]], w.edge_b)
    # Global ids: the tetrahedron's vertices are numbered after the box's.
    assert w.edge_vertex_ids[12:].min() >= 8
    # Box corners have 3 edges, tetrahedron corners 3 as well; incidence lists agree.
    for v, es in enumerate(w.vertex_edges):
        assert len(es) == 3
        assert np.all((w.edge_vertex_ids[es] == v).any(axis=1))
    assert np.allclose(w.aabb_min[1], [3, 0, 0]) and np.allclose(w.aabb_max[1], [4, 1, 1])
    assert w.tol == pytest.approx(1e-9 * np.sqrt(16 + 1 + 1))
    assert World([]).tol == 1e-12


def test_paper_path_is_free_and_straight_line_is_blocked() -> None:
    w = World([BOX])
    assert not w.polyline_blocked(PAPER_PATH)
    assert w.segments_blocked(PAPER_PATH[[0]], PAPER_PATH[[-1]]).tolist() == [True]
    assert w.first_blocking(PAPER_PATH[[0, 1]], PAPER_PATH[[-1, 2]]).tolist() == [0, -1]


def test_touching_is_not_blocked() -> None:
    w = World([ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "b")])
    P, Q = np.array(
        [
            # [segment start], [segment end], blocked?
            [[-1, 0.5, 1.0], [2, 0.5, 1.0]],  # along the top face
            [[-1, 0.0, 1.0], [2, 0.0, 1.0]],  # along a top edge, beyond both ends
            [[0.2, 0.0, 1.0], [0.7, 0.0, 1.0]],  # a piece of an edge
            [[0, 0, 0], [1, 1, 0]],  # diagonal of the bottom face
            [[-1, -1, -1], [0, 0, 0]],  # ends at a corner
            [[0.5, 0.5, 2.0], [0.5, 0.5, 1.0]],  # ends on a face
            [[-1, 1, 0.5], [1, -1, 0.5]],  # touches a vertical edge at one point
            [[-1, 0.5, 2.5], [2, 0.5, -0.5]],  # cuts off the top edge at x=1
            [[0.5, 0.5, 1.0], [0.5, 0.5, 0.0]],  # through the inside, face to face
            [[-1, 0.5, 0.5], [2, 0.5, 0.5]],  # straight through
            [[0.5, 0.5, 0.5], [0.6, 0.5, 0.5]],  # wholly inside
            [[0.5, 0.5, 1.0 - 1e-6], [0.7, 0.5, 1.0 - 1e-6]],  # just below the top face
            [[0.5, 0.5, 1.0 - 1e-12], [0.7, 0.5, 1.0 - 1e-12]],  # within tol of the top face
        ],
        dtype=float,
    ).transpose(1, 0, 2)
    expect = [False, False, False, False, False, False, False, True, True, True, True, True, False]
    assert w.segments_blocked(P, Q).tolist() == expect
    # Same answers with the roles of P and Q swapped.
    assert w.segments_blocked(Q, P).tolist() == expect


def test_grazing_a_corner_depends_on_depth() -> None:
    w = World([ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "b")])
    # Segments in the plane x + y = 2 - e pass the corner edge (1, 1, z) at depth ~ e / 2.
    e = np.array([-1e-3, 0.0, 1e-11, 1e-4])
    P = np.column_stack([2 - e - 2.0, np.full(4, 2.0), np.full(4, 0.5)])
    Q = np.column_stack([2 - e, np.zeros(4), np.full(4, 0.5)])
    assert w.segments_blocked(P, Q).tolist() == [False, False, False, True]


def test_agrees_with_dense_sampling_on_random_segments() -> None:
    rng = np.random.default_rng(5)
    obs = [
        ConvexPolyhedron.box([0, 0, 0], [1, 2, 1], "b0"),
        ConvexPolyhedron.from_points(rng.normal(size=(12, 3)) + [3, 1, 0.5], "rock"),
        ConvexPolyhedron.sphere([1.5, 4, 1], [0.8, 0.8, 0.8], "ball").grown(0.1),
    ]
    w = World(obs)
    P = rng.uniform([-1, -1, -1], [5, 6, 3], size=(600, 3))
    Q = rng.uniform([-1, -1, -1], [5, 6, 3], size=(600, 3))
    got = w.segments_blocked(P, Q)
    assert 0.2 < got.mean() < 0.9
    # Sampling can only miss short chords: anything it finds must be blocked, and
    # only a few blocked segments (short chords near a corner) may escape it.
    sampled = brute_force_blocked(obs, P, Q, depth=1e-9)
    assert np.all(got[sampled])
    assert (got & ~sampled).sum() <= 0.01 * len(P)
    # Per-obstacle answers are consistent with the combined one.
    by = w.segments_blocked_by(P, Q)
    assert np.array_equal(by.any(axis=1), got)
    first = w.first_blocking(P, Q)
    assert np.array_equal(first >= 0, got)
    assert np.all(by[got, first[got]])


def grazing_cases(seed: int = 0) -> tuple[World, np.ndarray, np.ndarray]:
    """Generated grazing segments: along faces, along and through edges, through vertices,
    between the points where overlapping obstacles' edges are clipped (those lie exactly
    ``tol`` deep in the other obstacle), plus chords, on boxes, rotated boxes, random
    hulls and overlapping pairs."""
    rng = np.random.default_rng(seed)
    obs = [ConvexPolyhedron.box([0, 0, 0], [2, 1, 1.5], "box"),
           ConvexPolyhedron.box([1.2, 0.3, 0.2], [3, 2, 1], "overlap"),
           ConvexPolyhedron.box([2, 1, 1.5], [3.1, 1.7, 2.5], "corner_touch")]
    c, s_ = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
    obs.append(ConvexPolyhedron.box([0, 0, 0], [1, 1.3, 0.8], "rot").transformed(rot, [5, 0.5, 0.3]))
    for k in range(3):
        pts = rng.normal(size=(12, 3)) * rng.uniform(0.4, 1.0, 3) + [8 + 1.2 * k, 0.5 * k, 0.4 * k]
        obs.append(ConvexPolyhedron.from_points(pts, f"hull{k}"))
    obs.append(obs[0].grown(0.15).transformed(np.eye(3), [0, 4, 0]))
    w = World(obs)
    P, Q = [], []

    def add(p, q):
        P.append(np.asarray(p, float).reshape(-1, 3))
        Q.append(np.asarray(q, float).reshape(-1, 3))

    for o in w.obstacles:
        V = o.vertices
        for poly in o.facet_polygons:
            i, j = np.triu_indices(len(poly), 1)
            add(V[poly[i]], V[poly[j]])                                # face edges and diagonals
            wts = rng.dirichlet(np.ones(len(poly)), (2, 20))
            add(wts[0] @ V[poly], wts[1] @ V[poly])                  # along the face
            ext = V[poly[j]] - V[poly[i]]
            add(V[poly[i]] - 0.3 * ext, V[poly[j]] + 0.3 * ext)      # through vertices, in the face plane
        d = V[o.edges[:, 1]] - V[o.edges[:, 0]]
        add(V[o.edges[:, 0]] - 0.5 * d, V[o.edges[:, 1]] + 0.5 * d)  # along edges, beyond both ends
        mid = 0.5 * (V[o.edges[:, 0]] + V[o.edges[:, 1]])
        u = rng.normal(size=mid.shape)
        add(mid - u, mid + u)                                        # through edge interiors
        i, j = np.triu_indices(len(V), 1)
        add(V[i], V[j])                                              # all vertex pairs (chords too)
    X = w.vertex_points                                              # includes the clipped points
    i, j = np.triu_indices(len(X), 1)
    same = w.vertex_owner[i] == w.vertex_owner[j]
    add(X[i[same]], X[j[same]])
    return w, np.vstack(P), np.vstack(Q)


def test_grazing_segments_answered_the_same_in_any_batch_and_either_direction() -> None:
    """Each answer is a function of the segment alone: whole batch, one by one, shuffled
    batches of other sizes, and the reversed segments all agree (issue 9)."""
    w, P, Q = grazing_cases()
    rng = np.random.default_rng(1)
    full = w.segments_blocked(P, Q)
    assert 0.05 < full.mean() < 0.95                 # grazing cases both ways, not one answer
    assert np.array_equal(w.segments_blocked(Q, P), full)
    assert np.array_equal(w.segments_blocked_by(P, Q).any(axis=1), full)
    assert np.array_equal(w.segments_blocked_by(Q, P), w.segments_blocked_by(P, Q))
    one = np.array([w.segments_blocked(P[k:k + 1], Q[k:k + 1])[0] for k in range(len(P))])
    assert np.array_equal(one, full)
    for size in (3, 17, 256, 1000):
        perm = rng.permutation(len(P))
        got = np.zeros(len(P), bool)
        for c in range(0, len(P), size):
            idx = perm[c:c + size]
            flip = rng.random(len(idx)) < 0.5               # mixed directions within a batch
            a = np.where(flip[:, None], Q[idx], P[idx])
            b = np.where(flip[:, None], P[idx], Q[idx])
            got[idx] = w.segments_blocked(a, b)
        assert np.array_equal(got, full), size


@pytest.mark.parametrize("kind", ["shelf", "rock"])
def test_compiled_segment_test_agrees_with_the_numpy_reference(kind) -> None:
    """Away from grazing (random end points), the compiled test with its spatial index gives
    exactly the former all-against-all numpy test's answers (bench/reference/world_numpy.py)."""
    from common import load_reference

    from pathcoord_ros.core.world.scene import scene_from_dict

    ref = load_reference("world_numpy")              # also puts the repository on sys.path
    generate_scene = load_reference("scenegen", package="bench").generate_scene

    w = scene_from_dict(generate_scene(5, 60, kind, seed=3)).world()
    rng = np.random.default_rng(2)
    lo, hi = w.bounds
    P, Q = rng.uniform(lo, hi, (20000, 3)), rng.uniform(lo, hi, (20000, 3))
    Q[:5000] = P[:5000] + rng.normal(size=(5000, 3)) * 0.3          # short segments too
    got = w.segments_blocked(P, Q)
    assert 0.1 < got.mean() < 0.9
    assert np.array_equal(got, ref.segments_blocked(w, P, Q))
    assert np.array_equal(w.segments_blocked_by(P[:3000], Q[:3000]), ref.segments_blocked_by(w, P[:3000], Q[:3000]))


def test_points_inside_and_depth() -> None:
    a = ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "a")
    b = ConvexPolyhedron.box([0.5, 0, 0], [2, 1, 1], "b")
    w = World([a, b])
    X = np.array([[0.2, 0.5, 0.5], [0.7, 0.5, 0.5], [1.5, 0.5, 0.5], [1.0, 0.5, 0.5], [3, 3, 3], [0, 0, 0]])
    assert w.points_inside(X).tolist() == [0, 0, 1, 1, -1, -1]
    d = w.depth(X)
    assert d.shape == (6, 2)
    assert d[0].tolist() == pytest.approx([0.2, -0.3])
    assert w.points_inside(np.array([[1.0, 0.5, 1.0]])).tolist() == [-1]


def test_empty_world_and_empty_queries() -> None:
    w = World([])
    assert w.segments_blocked(np.zeros((3, 3)), np.ones((3, 3))).tolist() == [False] * 3
    assert w.points_inside(np.zeros((2, 3))).tolist() == [-1, -1]
    w2 = World([BOX])
    assert w2.segments_blocked(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)
    assert not w2.polyline_blocked(np.zeros((1, 3)))
    # A zero-length segment is never blocked, even inside.
    assert w2.segments_blocked([[5, 2, 1]], [[5, 2, 1]]).tolist() == [False]


def test_paths_along_grown_edges_are_free() -> None:
    # The tour planner moves along the edges of grown obstacles: every edge of the grown
    # box, and every segment between two vertices of one grown facet, must be free.
    g = BOX.grown(0.2)
    w = World([g, BOX.transformed(np.eye(3), [20, 0, 0]).grown(0.2)])
    assert not w.segments_blocked(w.edge_a, w.edge_b).any()
    for poly in g.facet_polygons:
        i, j = np.triu_indices(len(poly), 1)
        assert not w.segments_blocked(g.vertices[poly[i]], g.vertices[poly[j]]).any()
    # ... while the chords between opposite corners are blocked.
    lo, hi = g.bounds
    assert w.segments_blocked([lo], [hi]).tolist() == [True]


def test_seam_between_touching_obstacles_is_blocked() -> None:
    a = ConvexPolyhedron.box([0, 0, 0], [2, 4, 3], "left")
    lid = ConvexPolyhedron.box([-0.5, 1, 3], [5.5, 3, 4], "lid")
    w = World([a, lid])
    assert len(w.seams) == 1
    P, Q = np.array(
        [
            [[0.5, 2, 3], [1.5, 2.5, 3]],  # inside the seam: inside the union
            [[-1, 2, 3], [6, 2, 3]],  # across the whole seam
            [[0, 1.5, 3], [0, 2.5, 3]],  # along the left's top edge: a boundary of the union
            [[-1, 0.5, 3], [1, 0.5, 3]],  # on the left's top face, outside the lid
            [[0.5, 1, 3], [1.5, 1, 3]],  # along the lid's bottom edge
        ],
        dtype=float,
    ).transpose(1, 0, 2)
    expect = [True, True, False, False, False]
    assert w.segments_blocked(P, Q).tolist() == expect
    by = w.segments_blocked_by(P, Q)
    assert by[:, 0].tolist() == expect and by[:, 1].tolist() == expect
    assert w.points_inside([[1, 2, 3], [0, 2, 3], [1, 0.5, 3]]).tolist() == [0, -1, -1]
    # On request (as the reference solutions assume) the zero-width slit is passable.
    w0 = World([a, lid], block_seams=False)
    assert len(w0.seams) == 1 and not w0.segments_blocked(P, Q).any()
    assert w0.points_inside([[1, 2, 3]]).tolist() == [-1]
    # Separated by a gap, no seam.
    w2 = World([a, lid.transformed(np.eye(3), [0, 0, 1e-3])])
    assert w2.seams == [] and not w2.segments_blocked(P[:1], Q[:1])[0]


def test_four_boxes_around_one_line_leave_no_passage_along_it() -> None:
    boxes = [ConvexPolyhedron.box([x, y, 0], [x + 1, y + 1, 1], f"b{x}{y}") for x in (0, 1) for y in (0, 1)]
    w = World(boxes)
    # along the line x = y = 1 where all four meet: inside their union
    assert w.segments_blocked([[1, 1, -1]], [[1, 1, 2]])[0]
    assert w.segments_blocked([[1, 1, 0.2]], [[1, 1, 0.8]])[0]
    # three boxes only (one quadrant empty): the line is on the union's boundary, free
    w3 = World(boxes[:3])
    assert not w3.segments_blocked([[1, 1, -1]], [[1, 1, 2]])[0]
    # along the top edge line of two touching boxes: a boundary, free
    assert not w.segments_blocked([[1, -1, 1]], [[1, 3, 1]])[0]


def test_overlapping_boxes_is_the_brute_force_pairing_with_boxes_of_any_size() -> None:
    """The box pairing (KD-trees per size class) finds exactly the overlapping pairs, sorted
    by j then i, also when a few long boxes sit among many tiny ones: a grown scan's
    short bevel edges beside its long ones once made one tree's balls span the scene."""
    from pathcoord_ros.core.world.spatial import overlapping_boxes

    rng = np.random.default_rng(5)
    lo_a = rng.uniform(-5, 5, (3000, 3))
    ext = np.where(rng.random((3000, 1)) < 0.003, 6.0, 10.0 ** rng.uniform(-3, -1, (3000, 1)))
    hi_a = lo_a + ext * rng.random((3000, 3))
    lo_b = rng.uniform(-5, 5, (200, 3))
    hi_b = lo_b + rng.uniform(0, 1.5, (200, 3))
    for pad in (0.0, 0.05):
        ia, jb = overlapping_boxes(lo_a, hi_a, lo_b, hi_b, pad=pad)
        ok = (np.all(lo_a[:, None] <= hi_b[None] + pad, axis=2) & np.all(hi_a[:, None] >= lo_b[None] - pad, axis=2))
        want_i, want_j = np.nonzero(ok)
        order = np.lexsort((want_i, want_j))
        assert len(ia) > 100
        np.testing.assert_array_equal(ia, want_i[order])
        np.testing.assert_array_equal(jb, want_j[order])
    # a point box among them (zero size) and all boxes alike
    one = np.zeros((1, 3))
    ia, jb = overlapping_boxes(one, one, lo_b, hi_b)
    assert np.array_equal(ia, np.zeros(len(ia), int)) and all(np.all(lo_b[j] <= 0) and np.all(hi_b[j] >= 0) for j in jb)
