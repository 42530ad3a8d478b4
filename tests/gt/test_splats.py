"""Splat geometry (size, orientation, threshold rule, cap) and exact point-mesh distances."""

from __future__ import annotations

import numpy as np

from rdc.formats.mesh import TriangleMesh
from rdc.gt.distance import MeshDistance, closest_points_on_triangles, point_triangle_distances
from rdc.gt.splats import (
    create_splats,
    reconstruction_splats,
    splat_half_sizes,
    splat_quads,
    tangent_axes,
)


def _plane(size: float = 4.0, n: int = 9) -> TriangleMesh:
    """A z = 0 grid from -size/2 to size/2."""
    axis = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(axis, axis)
    vertices = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    faces = np.concatenate(
        [np.column_stack([a, a + 1, a + n + 1]), np.column_stack([a, a + n + 1, a + n])]
    )
    return TriangleMesh(vertices, faces)


def test_closest_points_match_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    a, b, c = rng.normal(size=(3, 300, 3))
    p = 2 * rng.normal(size=(300, 3))
    got = point_triangle_distances(p, a, b, c)
    s, t = np.meshgrid(np.linspace(0, 1, 150), np.linspace(0, 1, 150))
    keep = s + t <= 1
    s, t = s[keep], t[keep]
    for i in range(0, 300, 10):
        samples = a[i] + s[:, None] * (b[i] - a[i]) + t[:, None] * (c[i] - a[i])
        brute = np.linalg.norm(samples - p[i], axis=1).min()
        assert got[i] <= brute + 1e-12
        assert brute - got[i] < 0.02
    closest = closest_points_on_triangles(p, a, b, c)
    np.testing.assert_allclose(np.linalg.norm(closest - p, axis=1), got)


def test_mesh_distance_is_exact_against_brute_force() -> None:
    rng = np.random.default_rng(4)
    mesh = _plane()
    mesh = TriangleMesh(
        mesh.vertices + rng.normal(scale=0.05, size=mesh.vertices.shape), mesh.faces
    )
    points = rng.uniform(-3, 3, size=(400, 3))
    distance, face = MeshDistance(mesh).distances(points)
    tri = mesh.triangles()
    for i in range(0, 400, 7):
        each = point_triangle_distances(
            np.repeat(points[i : i + 1], len(tri), 0), *tri.transpose(1, 0, 2)
        )
        assert abs(each.min() - distance[i]) < 1e-12
        assert abs(each[face[i]] - distance[i]) < 1e-12
    within = MeshDistance(mesh).within(points, 0.5)
    np.testing.assert_array_equal(within, distance <= 0.5)


def test_tangent_axes_are_orthonormal_and_right_handed() -> None:
    normals = np.random.default_rng(5).normal(size=(100, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    right, up = tangent_axes(normals)
    for u, v in ((right, up), (right, normals), (up, normals)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", u, v), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(right, axis=1), 1)
    np.testing.assert_allclose(np.cross(right, up), normals, atol=1e-12)


def test_splat_quad_geometry() -> None:
    centre = np.array([[1.0, 2.0, 3.0]])
    normal = np.array([[0.0, 0.6, 0.8]])
    quad = splat_quads(centre, normal, np.array([0.05]))
    assert quad.vertices.shape == (4, 3) and quad.faces.shape == (2, 3)
    corners = quad.vertices.astype(np.float64)
    np.testing.assert_allclose(corners.mean(axis=0), centre[0], atol=1e-6)
    np.testing.assert_allclose((corners - centre) @ normal[0], 0, atol=1e-6)  # in the tangent plane
    sides = np.linalg.norm(np.diff(corners[[0, 1, 2, 3, 0]], axis=0), axis=1)
    np.testing.assert_allclose(sides, 0.1, atol=1e-6)  # side = 2 x half size
    for face in quad.faces:  # both triangles face the normal
        a, b, c = corners[face]
        assert np.cross(b - a, c - a) @ normal[0] > 0


def test_half_size_is_mean_distance_to_4_neighbours_capped() -> None:
    x, y = np.meshgrid(np.arange(10) * 0.04, np.arange(10) * 0.04)
    grid = np.column_stack([x.ravel(), y.ravel(), np.zeros(100)])
    isolated = np.array([[5.0, 5.0, 0.0]])
    xyz = np.concatenate([grid, isolated])
    half = splat_half_sizes(xyz, max_half_size_m=0.125)
    inner = (np.abs(x.ravel() - 0.18) < 0.1) & (np.abs(y.ravel() - 0.18) < 0.1)
    np.testing.assert_allclose(half[:100][inner], 0.04)  # the 4 grid neighbours
    assert half[-1] == 0.125  # the isolated point: capped


def test_threshold_rule_only_far_points_get_splats() -> None:
    mesh = _plane()
    heights = np.array([0.0, 0.02, 0.049, 0.051, 0.2, 1.0])
    xyz = np.column_stack([np.linspace(-1, 1, len(heights)), np.zeros(len(heights)), heights])
    normals = np.tile([0.0, 0.0, 1.0], (len(heights), 1))
    splats = create_splats(xyz, normals, mesh, threshold_m=0.05, max_splat_size_m=0.125)
    assert len(splats) == 2 * 3
    centres = splats.vertices.reshape(-1, 4, 3).mean(axis=1)
    np.testing.assert_allclose(np.sort(centres[:, 2]), [0.051, 0.2, 1.0], atol=1e-6)
    assert len(create_splats(xyz, normals, None, 0.05, 0.125)) == 2 * len(xyz)


def test_corner_test_adds_points_at_the_mesh_edge() -> None:
    mesh = _plane(size=2.0)  # ends at x = 1
    xyz = np.array([[0.0, 0.0, 0.0], [0.99, 0.0, 0.0], [1.5, 0.0, 0.0], [1.53, 0.0, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    plain = create_splats(xyz, normals, mesh, 0.05, 0.125)
    with_corners = create_splats(xyz, normals, mesh, 0.05, 0.125, corner_test=True)
    assert len(plain) == 2 * 2  # the two points beyond the edge
    assert len(with_corners) == 2 * 3  # and the one whose square overhangs it


def test_reconstruction_splats_cover_what_the_lidar_missed() -> None:
    mesh = _plane()  # the lidar's ground, z = 0, from -2 to 2
    lidar = np.array([[1.5, 1.5, 3.0]])  # and one point on a roof
    points = np.array(
        [
            [0.0, 0.0, 0.05],  # on the ground: the mesh explains it
            [1.5, 1.5, 3.1],  # on the roof: a lidar point is near
            [0.0, 0.0, 1.0],  # a pole's side, seen by the cameras only
            [0.5, 0.0, 1.0],
            [9.0, 9.0, 1.0],  # far from everything, but no known viewpoint
        ]
    )
    viewpoints = np.tile([10.0, 0.0, 1.0], (len(points), 1))
    viewpoints[4] = np.nan
    splats = reconstruction_splats(points, viewpoints, lidar, mesh, gap_m=0.2, max_half_size_m=0.25)
    assert len(splats) == 2 * 2
    quads = splats.vertices.reshape(-1, 4, 3)
    np.testing.assert_allclose(quads.mean(axis=1), points[2:4], atol=1e-9)
    # each square faces its cameras (+x) and has the capped half side
    assert np.allclose(quads[:, :, 0], quads[:, :1, 0])
    np.testing.assert_allclose(np.abs(quads[:, :, 1:] - points[2:4, None, 1:]).max(), 0.25)
    assert len(reconstruction_splats(points[:2], viewpoints[:2], lidar, mesh, 0.2, 0.25)) == 0
