"""Statistical outlier removal and voxel subsampling."""

from __future__ import annotations

import numpy as np
from lidar_scene import textured_scene
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from rdc.formats.cloud import PointCloud
from rdc.lidar.filtering import (
    VoxelMode,
    mean_neighbour_distances,
    remove_statistical_outliers,
    statistical_outliers,
    voxel_groups,
    voxel_subsample,
    voxel_subsample_indices,
)


def test_mean_distances_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3))
    k = 5
    distances = np.sort(cdist(points, points), axis=1)[:, 1 : k + 1]  # itself excluded
    np.testing.assert_allclose(
        mean_neighbour_distances(points, k), distances.mean(axis=1), rtol=1e-6
    )


def test_pcl_threshold_rule() -> None:
    rng = np.random.default_rng(1)
    points = rng.normal(size=(2000, 3))
    result = statistical_outliers(points, k=8, std_ratio=1.0)
    means = result.mean_distances_m.astype(np.float64)
    expected = means.mean() + 1.0 * means.std(ddof=1)
    assert abs(result.threshold_m - expected) < 1e-9
    np.testing.assert_array_equal(result.inliers, means <= result.threshold_m)


def test_sor_removes_injected_outliers() -> None:
    surface, _ = textured_scene(60_000, noise_m=0.01, seed=4)
    rng = np.random.default_rng(5)
    # isolated returns (birds, multipath) anywhere in the volume, at least 2 m off the surface
    candidates = rng.uniform([0, 0, -10], [40, 40, 25], (20_000, 3))
    far = cKDTree(surface).query(candidates)[0] > 2.0
    outliers = candidates[far][:600]
    cloud = PointCloud(xyz=np.vstack([surface, outliers]))
    is_outlier = np.r_[np.zeros(len(surface), bool), np.ones(len(outliers), bool)]
    kept, result = remove_statistical_outliers(cloud, k=10, std_ratio=3.0)
    removed = ~result.inliers
    recall = np.count_nonzero(removed & is_outlier) / np.count_nonzero(is_outlier)
    precision = np.count_nonzero(removed & is_outlier) / max(1, int(np.count_nonzero(removed)))
    print(f"SOR k=10 std=3: recall {recall:.3f}, precision {precision:.3f}")
    assert recall >= 0.98 and precision >= 0.98
    assert len(kept) == np.count_nonzero(result.inliers)


def test_voxel_subsampling_keeps_one_real_point_per_voxel() -> None:
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 10, (20_000, 3))
    voxel = 1.0
    kept = voxel_subsample_indices(points, voxel)
    cells = np.floor((points - points.min(axis=0)) / voxel).astype(int)
    occupied = {tuple(c) for c in cells}
    assert len(kept) == len(occupied) and len({tuple(c) for c in cells[kept]}) == len(kept)
    # each kept point is its voxel's point nearest to the voxel's centroid
    groups = voxel_groups(points, voxel)
    inverse = groups.inverse()
    for i in kept[:50]:
        members = points[inverse == inverse[i]]
        d = np.linalg.norm(members - members.mean(axis=0), axis=1)
        assert np.isclose(np.linalg.norm(points[i] - members.mean(axis=0)), d.min())


def test_voxel_centroid_mode_averages_and_keeps_attributes() -> None:
    points = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [1.5, 0.5, 0.5]])
    colors = np.array([[10, 10, 10], [20, 20, 20], [30, 30, 30]], dtype=np.uint8)
    cloud = PointCloud(xyz=points, colors=colors)
    out = voxel_subsample(cloud, 1.0, VoxelMode.CENTROID)
    order = np.argsort(out.xyz[:, 0])
    np.testing.assert_allclose(out.xyz[order], [[0.2, 0.2, 0.2], [1.5, 0.5, 0.5]])
    assert out.colors is not None and out.colors[order][1, 0] == 30
    nearest = voxel_subsample(cloud, 1.0)
    assert len(nearest) == 2 and set(map(tuple, nearest.xyz)) <= set(map(tuple, points))


def test_voxel_grid_too_fine_for_one_key_still_works() -> None:
    points = np.array([[0.0, 0.0, 0.0], [5e6, 5e6, 5e6], [1e-9, 0.0, 0.0]])
    assert len(voxel_subsample_indices(points, 1e-6)) == 2
