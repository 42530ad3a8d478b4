"""PCA normals against planes, a sphere and a hilly terrain; orientation."""

from __future__ import annotations

import numpy as np
import pytest
from lidar_scene import terrain_height, terrain_normals

from rdc.lidar.normals import NormalsMethod, estimate_normals, smallest_eigenvectors


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def test_closed_form_eigenvectors_match_numpy() -> None:
    rng = np.random.default_rng(0)
    rotations, _ = np.linalg.qr(rng.normal(size=(5000, 3, 3)))
    eigenvalues = np.sort(rng.uniform(0, 1, (5000, 3)) * [1e-4, 1, 1], axis=1)
    cov = rotations @ (eigenvalues[:, :, None] * rotations.transpose(0, 2, 1))
    vectors, values = smallest_eigenvectors(cov)
    expected_values, expected_vectors = np.linalg.eigh(cov)
    np.testing.assert_allclose(values, expected_values, atol=1e-12)
    cosine = np.abs(np.einsum("ij,ij->i", vectors, expected_vectors[:, :, 0]))
    assert cosine.min() > 1 - 1e-9


@pytest.mark.parametrize("method", list(NormalsMethod))
def test_tilted_plane(method: NormalsMethod) -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 20, (40_000, 2))
    normal = np.array([-0.3, 0.2, 1.0]) / np.linalg.norm([-0.3, 0.2, 1.0])
    z = (0.3 * xy[:, 0] - 0.2 * xy[:, 1]) + rng.normal(0, 0.003, len(xy))
    points = np.column_stack([xy, z])
    normals = estimate_normals(points, method=method, k=16, radius_m=0.3)
    assert normals.dtype == np.float32
    error = _angle_deg(normals.astype(np.float64), np.tile(normal, (len(points), 1)))
    assert np.median(error) < 1.0 and np.percentile(error, 99) < 5.0  # also all upwards


def test_sphere_towards_its_centre_and_upwards() -> None:
    rng = np.random.default_rng(2)
    directions = rng.normal(size=(30_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    centre = np.array([10.0, -5.0, 3.0])
    points = centre + 5.0 * directions
    inward = estimate_normals(points, method="radius", radius_m=0.5, viewpoints=centre)
    error = _angle_deg(inward.astype(np.float64), -directions)
    assert np.percentile(error, 99) < 3.0
    upward = estimate_normals(points, k=12)
    assert (upward[:, 2] >= 0).all()
    assert np.percentile(_angle_deg(np.abs(upward), np.abs(directions)), 95) < 3.0


def test_terrain_normals_within_a_few_degrees() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 40, (2, 100_000))
    points = np.column_stack([x, y, terrain_height(x, y) + rng.normal(0, 0.005, len(x))])
    normals = estimate_normals(points, method="radius", radius_m=0.4)
    error = _angle_deg(normals.astype(np.float64), terrain_normals(x, y))
    assert np.median(error) < 1.5 and np.percentile(error, 95) < 4.0


def test_per_point_sensor_positions_orient_each_normal() -> None:
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 10, (5000, 2))
    points = np.column_stack([xy, np.zeros(len(xy))])
    sensors = np.where(xy[:, :1] < 5, [[0.0, 0.0, -10.0]], [[0.0, 0.0, 10.0]])
    normals = estimate_normals(points, k=8, viewpoints=sensors)
    np.testing.assert_allclose(np.sign(normals[:, 2]), np.where(xy[:, 0] < 5, -1.0, 1.0))


def test_isolated_points_fall_back_to_nearest_neighbours() -> None:
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 100, (2000, 2))  # spacing ~ 2 m, radius 0.1 m: nobody near
    points = np.column_stack([xy, 0.01 * xy[:, 0]])
    normals = estimate_normals(points, method="radius", radius_m=0.1)
    assert np.isfinite(normals).all()
    assert np.median(normals[:, 2]) > 0.99


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="radius"):
        estimate_normals(np.zeros((10, 3)), method="radius")
    with pytest.raises(ValueError, match="at least 3"):
        estimate_normals(np.zeros((10, 3)), k=2)
