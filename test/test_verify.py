"""Tests of pathcoord_ros.core.coordinator.verify: independent python-fcl checks of paths and goals."""

from __future__ import annotations

import numpy as np
import pytest

from pathcoord_ros.core.coordinator.verify import Verifier, goals_inside, verify_path, verify_paths
from pathcoord_ros.core.world.geometry import ConvexPolyhedron
from pathcoord_ros.core.world.world import World

BOX = ConvexPolyhedron.box([2, 1, -3], [8, 3, 5], "box")
L1, L2 = [3, 0.5, 0.5], [3.5, 4, 3]
PAPER_PATH = np.array([L1, [2, 1, 1.068013230349866], [2, 3, 2.0841061864951236], L2])


def test_straight_line_through_box_is_flagged() -> None:
    v = verify_path([L1, L2], [BOX])
    assert len(v) == 1
    assert (v[0].segment, v[0].obstacle) == (0, "box")
    # The deepest point of L1 -> L2 inside the box, measured exactly.
    s = np.linspace(0, 1, 100_001)[:, None]
    x = np.asarray(L1) + s * (np.asarray(L2) - np.asarray(L1))
    exact = np.max(np.min(BOX.offsets - x @ BOX.normals.T, axis=1))
    assert v[0].depth == pytest.approx(exact, abs=1e-4) and v[0].distance == pytest.approx(-v[0].depth)
    assert "box" in str(v[0])


def test_paper_optimal_path_passes() -> None:
    assert verify_path(PAPER_PATH, [BOX]) == []
    # Its length is the paper's 5.519453...
    assert np.linalg.norm(np.diff(PAPER_PATH, axis=0), axis=1).sum() == pytest.approx(5.519453539987164)


def test_touching_is_allowed_without_clearance() -> None:
    along_face = [[0, 1, 0], [10, 1, 0]]
    along_edge = [[2, 1, -5], [2, 1, 7]]
    corner_touch = [[1, 0, 5], [3, 2, 5], [1, 4, 5]]  # on the top face, then away
    ends_on_face = [[5, 0, 0], [5, 1, 0]]
    for path in (along_face, along_edge, corner_touch, ends_on_face):
        assert verify_path(path, [BOX]) == [], path
    # A hair inside (1e-3) is a violation; a segment wholly inside too.
    assert len(verify_path([[0, 1.001, 0], [10, 1.001, 0]], [BOX])) == 1
    inside = verify_path([[4, 2, 0], [5, 2, 0]], [BOX])
    assert len(inside) == 1 and inside[0].depth == pytest.approx(1.0)


def test_clearance_rejects_touching_and_accepts_a_path_around_the_grown_box() -> None:
    r = 0.1
    bad = verify_path(PAPER_PATH, [BOX], clearance=r)
    assert {x.segment for x in bad} == {0, 1, 2}
    assert max(x.depth for x in bad) == pytest.approx(r)
    # Hand-built: the paper's path pushed out by r across the x = 2 face (x = 1.9) and
    # beyond the y = 1 and y = 3 faces, so it keeps distance >= r everywhere.
    around = np.array([L1, [1.9, 0.9, 1.068], [1.9, 3.1, 2.084], L2])
    assert not World([BOX.grown(r)]).polyline_blocked(around)
    assert verify_path(around, [BOX], clearance=r) == []
    assert len(verify_path(around, [BOX], clearance=0.11)) > 0


def test_verify_paths_tags_keys_and_goals_inside() -> None:
    rock = ConvexPolyhedron.from_points([[10, 0, 0], [11, 0, 0], [10, 1, 0], [10, 0, 1]], "rock")
    obs = [BOX, rock]
    into_rock = [[12, 3, 0], [10.1, 0.1, 0.1], [12, 0, 0]]  # to a point inside and out
    v = verify_paths({"0-1": PAPER_PATH, "1-2": into_rock, (2, 3): [L1, L2]}, obs)
    found = sorted((x.key, x.segment, x.obstacle) for x in v if x.key != (2, 3))
    assert found == [("1-2", 0, "rock"), ("1-2", 1, "rock")]
    assert [(x.key, x.obstacle) for x in v if x.key == (2, 3)] == [((2, 3), "box")]
    g = goals_inside([[0, 0, 0], [5, 2, 1], [2, 2, 2], [10.1, 0.1, 0.1]], obs)
    assert [(x.goal, x.obstacle) for x in g] == [(1, "box"), (3, "rock")]
    assert g[0].depth == pytest.approx(1.0)
    assert [x.goal for x in goals_inside([[1.95, 2, 0]], obs, clearance=0.1)] == [0]


def test_fcl_agrees_with_world_on_random_segments() -> None:
    rng = np.random.default_rng(7)
    obs = [
        BOX,
        ConvexPolyhedron.from_points(rng.normal(size=(12, 3)) + [0, 5, 0], "rock"),
        ConvexPolyhedron.sphere([9, 5, 2], [1, 1.5, 1], "egg"),
    ]
    P = rng.uniform([-2, -1, -4], [11, 7, 6], size=(2500, 3))
    Q = rng.uniform([-2, -1, -4], [11, 7, 6], size=(2500, 3))
    ver = Verifier(obs, tol=1e-7)
    fcl_bad = ver.segments_violate(P, Q)
    world_bad = World(obs, tol=1e-7).segments_blocked(P, Q)
    assert 0.2 < fcl_bad.mean() < 0.8
    # Disagreement is allowed only within tolerance of touching: where the world's own
    # verdict flips between tol / 10 and 10 tol.
    near_touching = World(obs, tol=1e-8).segments_blocked(P, Q) != World(obs, tol=1e-6).segments_blocked(P, Q)
    assert np.all(near_touching[fcl_bad != world_bad])
    # With clearance r: fcl's "too close" implies blocked by the grown obstacles
    # (they contain P + B(r)), and "blocked by grown" implies closer than 1.5 r.
    r = 0.3
    close = Verifier(obs, clearance=r, tol=1e-9).segments_violate(P, Q)
    grown_bad = World([o.grown(r) for o in obs]).segments_blocked(P, Q)
    assert np.all(grown_bad[close])
    loose = Verifier(obs, clearance=1.5 * r, tol=1e-9).segments_violate(P, Q)
    assert np.all(loose[grown_bad])


def test_verifier_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="path 7"):
        Verifier([BOX]).verify_path([[0, 0, np.nan], [1, 1, 1]], key=7)
    with pytest.raises(ValueError, match="clearance"):
        Verifier([BOX], clearance=-1)
    assert verify_path([[0, 0, 0], [0, 0, 0]], [BOX]) == []
    assert verify_path([[5, 2, 0], [5, 2, 0]], [BOX])[0].obstacle == "box"  # a point inside


def test_segments_along_edges_of_rotated_rocks_touch_only() -> None:
    # fcl's EPA reports large bogus penetrations for a segment lying along an edge of a
    # convex; the verifier must not (it decides on the eroded solid instead).
    rng = np.random.default_rng(8)
    for _ in range(10):
        pts = rng.normal(size=(12, 3)) * [3, 1, 2] + rng.uniform(-9, 9, 3)
        rock = ConvexPolyhedron.from_points(pts, "rock")
        w = World([rock])
        ver = Verifier([rock], tol=w.tol)
        P, Q = rock.vertices[rock.edges[:, 0]], rock.vertices[rock.edges[:, 1]]
        ext_p, ext_q = P + 0.5 * (P - Q), Q + 0.5 * (Q - P)  # beyond both ends
        assert not ver.segments_violate(np.vstack([P, ext_p]), np.vstack([Q, ext_q])).any()
        assert not w.segments_blocked(np.vstack([P, ext_p]), np.vstack([Q, ext_q])).any()
        # Chords between two vertices of one facet touch; a chord through the centroid does not.
        poly = rock.facet_polygons[0]
        assert verify_path(rock.vertices[[poly[0], poly[2]]], [rock], tol=w.tol) == []
        v0, c = rock.vertices[0], rock.centroid
        through = verify_path([v0, c + 3 * (c - v0)], [rock], tol=w.tol)
        assert len(through) == 1 and through[0].depth > 1e-3
    # With clearance, a path along the grown obstacle's edges keeps the distance.
    g = rock.grown(0.2)
    ver = Verifier([rock], clearance=0.2, tol=World([g]).tol)
    assert not ver.segments_violate(g.vertices[g.edges[:, 0]], g.vertices[g.edges[:, 1]]).any()
