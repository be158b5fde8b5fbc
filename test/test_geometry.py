"""Tests of pathcoord_ros.core.world.geometry: facets, true edges, constructors, growth."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from pathcoord_ros.core.base.errors import ShapeError
from pathcoord_ros.core.world.geometry import ConvexPolyhedron


def check_structure(p: ConvexPolyhedron) -> None:
    """Invariants every polyhedron must satisfy."""
    V, N, b = p.vertices, p.normals, p.offsets
    size = p.diameter
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
    # Every vertex is inside or on every facet plane.
    assert np.all(V @ N.T - b <= 1e-9 * size)
    # Euler: V - E + F = 2, each edge between two distinct facets, on both planes.
    assert len(V) - len(p.edges) + len(N) == 2
    assert np.all(p.edge_facets[:, 0] != p.edge_facets[:, 1])
    for e, (f, g) in zip(p.edges, p.edge_facets):
        for k in (f, g):
            assert np.all(np.abs(V[e] @ N[k] - b[k]) <= 1e-9 * size)
        # The two facets are not coplanar: a true edge.
        assert N[f] @ N[g] < 1 - 1e-9
    # Each facet polygon lies on its plane and is wound counter-clockwise seen from outside.
    for k, poly in enumerate(p.facet_polygons):
        assert len(poly) >= 3
        assert np.all(np.abs(V[poly] @ N[k] - b[k]) <= 1e-9 * size)
        w = V[poly]
        area_vec = np.cross(w - w[0], np.roll(w, -1, axis=0) - w[0]).sum(axis=0)
        assert area_vec @ N[k] > 0
    # Triangles wound outward: normals point away from the centroid; volume matches the hull.
    t = V[p.triangles]
    tn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert np.all(np.einsum("ij,ij->i", tn, t.mean(axis=1) - p.centroid) > 0)
    assert p.volume == pytest.approx(ConvexHull(V).volume, rel=1e-9)
    assert p.contains(p.centroid)


def test_box_has_true_facets_and_edges() -> None:
    b = ConvexPolyhedron.box([2, 1, -3], [8, 3, 5], "box")
    assert (len(b.vertices), len(b.normals), len(b.edges)) == (8, 6, 12)
    assert len(b.triangles) == 12
    check_structure(b)
    assert np.allclose(b.bounds, [[2, 1, -3], [8, 3, 5]])
    assert np.allclose(b.centroid, [5, 2, 1])
    assert b.volume == pytest.approx(96.0)
    lengths = np.linalg.norm(b.edge_segments[:, 1] - b.edge_segments[:, 0], axis=1)
    assert sorted(np.round(lengths, 9).tolist()) == [2.0] * 4 + [6.0] * 4 + [8.0] * 4


def test_from_points_merges_coplanar_triangles_and_drops_non_corner_points() -> None:
    g = np.stack(np.meshgrid(*[np.linspace(0.0, 1.0, 4)] * 3), -1).reshape(-1, 3)
    p = ConvexPolyhedron.from_points(g * [1, 2, 3] + [5, -1, 0.5], "grid")
    assert (len(p.vertices), len(p.normals), len(p.edges)) == (8, 6, 12)
    check_structure(p)
    # A pyramid: 4 facets meet at the apex.
    pyr = ConvexPolyhedron.from_points([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]], "pyr")
    assert (len(pyr.vertices), len(pyr.normals), len(pyr.edges)) == (5, 5, 8)
    check_structure(pyr)


def test_random_hulls_are_consistent() -> None:
    rng = np.random.default_rng(0)
    for _ in range(60):
        n = int(rng.integers(4, 40))
        pts = rng.normal(size=(n, 3)) * rng.uniform(0.1, 10, 3) + rng.uniform(-50, 50, 3)
        p = ConvexPolyhedron.from_points(pts, "rock")
        check_structure(p)
        assert p.volume == pytest.approx(ConvexHull(pts).volume, rel=1e-9)
        # Every input point inside or on the surface.
        assert np.all(p.signed_distance_lower_bound(pts) <= 1e-9 * p.diameter)


@pytest.mark.parametrize(
    "pts, what",
    [
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "at least 4"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.3, 0.2, 0]], "flat"),
        ([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], "collinear"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]], "non-finite"),
        ([[1, 1, 1]] * 5, "single point"),
    ],
)
def test_degenerate_points_raise_naming_obstacle(pts: list, what: str) -> None:
    with pytest.raises(ShapeError, match=f"'rock_7'.*{what}"):
        ConvexPolyhedron.from_points(pts, "rock_7")


def test_box_rejects_min_not_below_max() -> None:
    with pytest.raises(ShapeError, match="'shelf'.*in y"):
        ConvexPolyhedron.box([0, 1, 0], [1, 1, 1], "shelf")
    with pytest.raises(ShapeError, match="'shelf'"):
        ConvexPolyhedron.box([0, 0, 0], [1, np.inf, 1], "shelf")


def unit_vectors(n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1)[:, None]


def test_sphere_and_ellipsoid_circumscribe_the_true_shape() -> None:
    rng = np.random.default_rng(1)
    c = np.array([1.0, -2.0, 3.0])
    s = ConvexPolyhedron.sphere(c, [0.5, 0.5, 0.5], "ball")
    check_structure(s)
    assert 20 <= len(s.normals) <= 40
    # Inscribed radius equals the sphere radius: every facet is tangent.
    assert np.allclose(s.offsets - s.normals @ c, 0.5)
    on_sphere = c + 0.5 * unit_vectors(5000, rng)
    assert np.all(s.signed_distance_lower_bound(on_sphere) <= 1e-12)
    e = ConvexPolyhedron.sphere(c, [1.0, 2.0, 0.3], "egg")
    check_structure(e)
    on_ell = c + unit_vectors(5000, rng) * [1.0, 2.0, 0.3]
    assert np.all(e.signed_distance_lower_bound(on_ell) <= 1e-12)
    # ... and not absurdly larger.
    assert np.all(np.abs(e.bounds - [c - [1, 2, 0.3], c + [1, 2, 0.3]]) < 0.6)


def test_cylinder_is_a_circumscribed_prism_along_the_rotated_axis() -> None:
    rng = np.random.default_rng(2)
    a = 0.7
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    c = np.array([0.5, 1.0, 2.0])
    cy = ConvexPolyhedron.cylinder(c, R, 0.4, 2.0, "can")
    check_structure(cy)
    assert len(cy.normals) == 18 and len(cy.vertices) == 32
    th = rng.uniform(0, 2 * np.pi, 4000)
    z = rng.uniform(-1.0, 1.0, 4000)
    local = np.column_stack([0.4 * np.cos(th), 0.4 * np.sin(th), z])
    assert np.all(cy.signed_distance_lower_bound(local @ R.T + c) <= 1e-12)
    # The axis end points lie on the caps.
    assert np.allclose(cy.signed_distance_lower_bound(c + np.outer([1, -1], R[:, 2])), 0.0, atol=1e-12)


def test_transformed_moves_vertices_and_planes_together() -> None:
    b = ConvexPolyhedron.box([0, 0, 0], [1, 2, 3], "b")
    Rz = np.array([[0, -1.0, 0], [1.0, 0, 0], [0, 0, 1.0]])
    t = b.transformed(Rz, [10, 0, 0])
    check_structure(t)
    assert np.allclose(t.bounds, [[8, 0, 0], [10, 1, 3]])
    with pytest.raises(ShapeError, match="'b'.*rotation"):
        b.transformed(np.diag([1.0, 1.0, -1.0]), [0, 0, 0])


def box_distance(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance from points to an axis-aligned box."""
    return np.linalg.norm(np.maximum(np.maximum(lo - x, x - hi), 0.0), axis=1)


def test_grown_box_contains_minkowski_sum_with_bounded_overshoot() -> None:
    lo, hi = np.array([2.0, 1, -3]), np.array([8.0, 3, 5])
    b = ConvexPolyhedron.box(lo, hi, "box")
    r = 0.25
    g = b.grown(r)
    check_structure(g)
    assert b.grown(0.0) is b
    assert g.name == "box"
    rng = np.random.default_rng(3)
    x = rng.uniform(lo - 2 * r, hi + 2 * r, size=(200_000, 3))
    d = box_distance(x, lo, hi)
    # Containment: every point of P + B(r) is inside or on the grown polyhedron.
    assert np.all(g.signed_distance_lower_bound(x[d <= r]) <= 1e-12)
    # Points right on the sphere around each corner are inside too.
    corners = b.vertices
    sph = (corners[:, None, :] + r * unit_vectors(2000, rng)[None]).reshape(-1, 3)
    assert np.all(g.signed_distance_lower_bound(sph) <= 1e-12)
    # Overshoot: the farthest point of g from P is a vertex of g (distance is convex).
    hausdorff = box_distance(g.vertices, lo, hi).max()
    assert r <= hausdorff < 1.3 * r


def test_grown_random_hull_contains_minkowski_sum() -> None:
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(15, 3)) * [2, 1, 0.5]
    p = ConvexPolyhedron.from_points(pts, "rock")
    r = 0.3
    g = p.grown(r)
    check_structure(g)
    # Points p + r u with p on the surface (on triangles) and u any unit vector.
    t = p.vertices[p.triangles]
    k = rng.integers(0, len(t), 50_000)
    w = rng.dirichlet([1, 1, 1], 50_000)
    on_surface = np.einsum("ij,ijk->ik", w, t[k])
    x = on_surface + r * unit_vectors(50_000, rng)
    assert np.all(g.signed_distance_lower_bound(x) <= 1e-9)
    assert np.all(g.signed_distance_lower_bound(p.vertices + r * p.normals[0]) <= 1e-9)
    with pytest.raises(ShapeError, match="'rock'"):
        p.grown(-1.0)


def test_contains_is_strict() -> None:
    b = ConvexPolyhedron.box([0, 0, 0], [1, 1, 1], "b")
    x = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 1.0], [1, 1, 1], [0.5, 0.5, 1 - 1e-6], [2, 0, 0]])
    assert b.contains(x, tol=1e-9).tolist() == [True, False, False, True, False]
    assert b.contains(x, tol=1e-5).tolist() == [True, False, False, False, False]


def test_mesh_file_box_stl_float32_merges_to_six_facets(tmp_path) -> None:
    m = trimesh.creation.box(extents=[1.0, 2.0, 3.0]).subdivide().subdivide()
    m.apply_translation([0.1, 0.2, 0.3])
    path = tmp_path / "box.stl"
    m.export(path)  # STL stores float32
    p, warnings = ConvexPolyhedron.from_mesh_file(path, "crate", scale=(2, 1, 1))
    assert warnings == []
    assert (len(p.vertices), len(p.normals), len(p.edges)) == (8, 6, 12)
    assert np.allclose(p.bounds, [[-0.8, -0.8, -1.2], [1.2, 1.2, 1.8]], atol=1e-6)
    check_structure(p)
    T = np.eye(4)
    T[:3, 3] = [0, 0, 10]
    q, _ = ConvexPolyhedron.from_mesh_file(path, "crate", transform=T)
    assert np.allclose(q.bounds[:, 2], [8.8, 11.8], atol=1e-6)


def test_mesh_file_non_convex_becomes_hull_with_warning(tmp_path) -> None:
    m = trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=1.0)
    path = tmp_path / "ring.obj"
    m.export(path)
    p, warnings = ConvexPolyhedron.from_mesh_file(path, "ring")
    assert len(warnings) == 1 and "not convex" in warnings[0] and "'ring'" in warnings[0]
    check_structure(p)
    # The hole is filled: the axis point is inside.
    assert p.contains([0.0, 0.0, 0.0])


def test_mesh_file_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(ShapeError, match="nope.stl"):
        ConvexPolyhedron.from_mesh_file(tmp_path / "nope.stl", "x")
    bad = tmp_path / "garbage.stl"
    bad.write_bytes(b"this is not a mesh at all")
    with pytest.raises(ShapeError, match="garbage.stl"):
        ConvexPolyhedron.from_mesh_file(bad, "x")
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(ShapeError, match="flat.obj"):
        ConvexPolyhedron.from_mesh_file(flat, "x")


def test_huge_mesh_is_hulled_fast_and_simplified_conservatively() -> None:
    m = trimesh.creation.icosphere(subdivisions=7, radius=2.0)  # 327,680 triangles
    assert len(m.faces) > 200_000
    p, warnings = ConvexPolyhedron.from_trimesh(m, "dome")
    assert any("directly" in w for w in warnings)
    assert any("simplified" in w for w in warnings)
    assert len(p.normals) <= 512
    check_structure(p)
    # Conservative: every mesh vertex inside or on it, and it is close to the sphere.
    sample = m.vertices[:: 7]
    assert np.all(p.signed_distance_lower_bound(sample) <= 1e-9)
    assert np.linalg.norm(p.vertices, axis=1).max() < 2.1


def test_growth_follows_rounded_edges_within_one_percent_and_never_cuts_the_sum():
    from pathcoord_ros.core.world.geometry import fibonacci_directions
    from pathcoord_ros.core.world.seams import wall_polyhedron

    r = 0.4
    u = fibonacci_directions(4000)
    for p in (ConvexPolyhedron.box([0, 0, 0], [1, 2, 3], "b"),
              wall_polyhedron([[0, 0, 0], [4, 0, 0], [4, 0, 3], [0, 0, 3]], "w"),
              ConvexPolyhedron.from_points([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], "t")):
        g = p.grown(r)
        assert np.all(g.support(u) >= p.support(u) + r - 1e-9)          # contains P + B(r)
        # directions whose support on P is an edge (between its two facet normals)
        a, b = p.normals[p.edge_facets[:, 0]], p.normals[p.edge_facets[:, 1]]
        t = np.linspace(0.02, 0.98, 25)
        m = (1 - t)[None, :, None] * a[:, None] + t[None, :, None] * b[:, None]
        m = (m / np.linalg.norm(m, axis=2)[..., None]).reshape(-1, 3)
        assert np.all(g.support(m) - p.support(m) - r <= 0.01 * r)
