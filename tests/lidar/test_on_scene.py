"""Lidar preparation on the tiny synthetic scene, against its truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rdc.formats.cloud_io import read_ply
from rdc.formats.mesh import read_mesh
from rdc.formats.meshlab import read_project
from rdc.lidar.filtering import statistical_outliers
from rdc.lidar.las2ply import las_to_ply
from rdc.lidar.normals import estimate_normals
from rdc.lidar.prepare import find_lidar_inputs, prepare_lidar


def _converted(tiny_scene: Path, tmp_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The scan as las2ply writes it, and the truth's outlier mask (same point order)."""
    result = las_to_ply([tiny_scene / "Input/Lidar/scan_01.las"], tmp_path, system="epsg:2154")
    xyz = read_ply(result.clouds[0].ply_path).xyz
    outliers = np.zeros(len(xyz), dtype=bool)
    outliers[np.load(tiny_scene / "truth/lidar/scan_01_outliers.npy")] = True
    return xyz, outliers


def test_the_generators_outliers_are_removed(tiny_scene: Path, tmp_path: Path) -> None:
    xyz, outliers = _converted(tiny_scene, tmp_path)
    removed = ~statistical_outliers(xyz, k=10, std_ratio=3.0).inliers
    recall = (removed & outliers).sum() / outliers.sum()
    precision = (removed & outliers).sum() / removed.sum()
    print(f"SOR k=10 std=3 on the tiny scene: recall {recall:.3f}, precision {precision:.3f}")
    # Measured 2026-12-13: recall 0.846, precision 0.965 (std 6: 0.665 / 0.985); the
    # outliers the test misses lie within a few neighbours' spacing of a surface.
    assert recall > 0.8 and precision > 0.9


def test_normals_agree_with_the_mesh(tiny_scene: Path, tmp_path: Path) -> None:
    xyz, outliers = _converted(tiny_scene, tmp_path)
    normals = estimate_normals(xyz, method="radius", radius_m=0.5)
    mesh = read_mesh(tiny_scene / "truth/mesh.ply")
    triangles = mesh.vertices.astype(np.float64)[mesh.faces]
    face_normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    face_normals /= np.linalg.norm(face_normals, axis=1, keepdims=True)
    _, nearest = cKDTree(triangles.mean(axis=1)).query(xyz[~outliers])
    cosine = np.abs(np.sum(normals[~outliers] * face_normals[nearest], axis=1))
    angles = np.degrees(np.arccos(np.clip(cosine, 0.0, 1.0)))
    print(f"normal error: median {np.median(angles):.2f} deg, 90 % {np.percentile(angles, 90):.2f}")
    # Measured 2026-12-13: median 0.86 deg, 90th percentile 2.2 deg.
    assert np.median(angles) < 2.0 and np.percentile(angles, 90) < 5.0


@pytest.mark.slow
def test_the_second_scans_offset_is_recovered(small_lidar_scene: Path, tmp_path: Path) -> None:
    scans = json.loads((small_lidar_scene / "truth/scene.json").read_text())["lidar"]
    true_from_written = [np.array(scan["true_from_written_world"]) for scan in scans]
    prepared = prepare_lidar(
        find_lidar_inputs(small_lidar_scene / "Input/Lidar"),
        tmp_path / "Lidar",
        tmp_path / "lidar.mlp",
        system="epsg:2154",
        sor=(10, 6.0),
        pointcloud_resolution=None,
        pcl_util=None,
    )
    first, second = (m.project_from_mesh for m in read_project(prepared.mlp_path).meshes)
    found = np.linalg.inv(first) @ second  # the second scan in the first one's frame
    expected = np.linalg.inv(true_from_written[0]) @ true_from_written[1]
    assert not np.allclose(expected, np.eye(4), atol=1e-3)  # the scan was really mis-posed
    error = np.linalg.inv(expected) @ found
    angle_deg = np.degrees(Rotation.from_matrix(error[:3, :3]).magnitude())
    corners = np.array([[x, y, z] for x in (-80, 80) for y in (-80, 80) for z in (-10, 30)], float)
    displacement = np.abs(corners @ error[:3, :3].T + error[:3, 3] - corners).max()
    print(f"second scan: {angle_deg:.5f} deg, {1000 * displacement:.2f} mm over the site")
    # From 0.29 deg and 364 mm off. The ICP's error depends on its random draw of points:
    # measured 2026-12-25 over seeds 0-5, 0.00023-0.00107 deg and 1.0-2.3 mm over the 120 m
    # site (seed 0, the default, 0.00107 deg and 2.05 mm; 0.00016 deg and 0.8 mm on
    # 2026-12-13, with other library versions drawing other points).
    assert angle_deg < 0.0025 and displacement < 0.005
