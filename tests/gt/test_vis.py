"""COLMAP .vis files, visibility transfer and voxel subsampling."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from rdc.errors import RdcError
from rdc.formats.vis import Visibility, read_vis, write_vis
from rdc.gt.occluders import transfer_visibility
from rdc.lidar.filtering import voxel_means


def _colmap_bytes(lists: list[list[int]]) -> bytes:
    """What COLMAP's WritePointsVisibility writes: uint64 N, then per point uint32 n + n uint32."""
    out = struct.pack("<Q", len(lists))
    for images in lists:
        out += struct.pack("<I", len(images)) + struct.pack(f"<{len(images)}I", *images)
    return out


LISTS = [[0, 1, 2], [1, 3], [], [0, 2, 3, 4], [7]]


def test_write_is_byte_for_byte_colmap(tmp_path: Path) -> None:
    path = write_vis(tmp_path / "fused.ply.vis", Visibility.from_lists(LISTS))
    assert path.read_bytes() == _colmap_bytes(LISTS)


def test_read_colmap_file(tmp_path: Path) -> None:
    path = tmp_path / "a.vis"
    path.write_bytes(_colmap_bytes(LISTS))
    visibility = read_vis(path, expected_points=len(LISTS))
    assert visibility.to_lists() == LISTS
    assert visibility.counts.tolist() == [3, 2, 0, 4, 1]


def test_round_trip_large(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    lists = [rng.integers(0, 500, rng.integers(0, 12)).tolist() for _ in range(5000)]
    path = write_vis(tmp_path / "b.vis", Visibility.from_lists(lists))
    assert read_vis(path).to_lists() == lists


def test_bad_files_raise(tmp_path: Path) -> None:
    path = tmp_path / "c.vis"
    path.write_bytes(_colmap_bytes(LISTS)[:-4])
    with pytest.raises(RdcError, match="truncated"):
        read_vis(path)
    path.write_bytes(_colmap_bytes(LISTS)[:20])  # cut inside the third point's count chain
    with pytest.raises(RdcError, match="truncated: ends before its 5 points"):
        read_vis(path)
    path.write_bytes(_colmap_bytes(LISTS) + struct.pack("<2I", 1, 2))
    with pytest.raises(RdcError, match="2 values after the last point"):
        read_vis(path)
    path.write_bytes(_colmap_bytes([]))
    assert len(read_vis(path)) == 0
    path.write_bytes(_colmap_bytes(LISTS))
    with pytest.raises(RdcError, match="holds 5 points"):
        read_vis(path, expected_points=6)
    with pytest.raises(RdcError, match="no such"):
        read_vis(tmp_path / "missing.vis")


def test_take_gathers_rows_with_repeats() -> None:
    visibility = Visibility.from_lists(LISTS)
    assert visibility.take(np.array([3, 0, 3, 2])).to_lists() == [LISTS[3], LISTS[0], LISTS[3], []]


def test_transfer_takes_the_nearest_reconstructed_point() -> None:
    source = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    visibility = Visibility.from_lists([[1, 2], [3], [4, 5, 6]])
    target = np.array([[0.4, 0.1, 0], [9, 1, 0], [0.2, 8, 0], [0.1, 0, 0]])
    moved, distance = transfer_visibility(source, visibility, target)
    assert moved.to_lists() == [[1, 2], [3], [4, 5, 6], [1, 2]]
    np.testing.assert_allclose(distance, np.linalg.norm(target - source[[0, 1, 2, 0]], axis=1))


def test_voxel_subsample_averages_each_voxel() -> None:
    xyz = np.array([[0.01, 0.01, 0], [0.09, 0.05, 0], [0.32, 0.0, 0], [0.38, 0.0, 0.0]])
    normals = np.array([[0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    mean, mean_normals, _ = voxel_means(xyz, 0.1, normals)
    assert mean_normals is not None
    order = np.argsort(mean[:, 0])
    np.testing.assert_allclose(mean[order], [[0.05, 0.03, 0], [0.35, 0, 0]])
    np.testing.assert_allclose(
        mean_normals[order], [[0, np.sqrt(0.5), np.sqrt(0.5)], [1, 0, 0]], atol=1e-6
    )


def test_viewpoints_from_visibility_orient_towards_the_cameras() -> None:
    from rdc.gt.occluders import lidar_viewpoints, mean_viewpoints

    centres = np.array([[0.0, 0, 10], [2, 0, 10], [100, 100, 100]])
    visibility = Visibility.from_lists([[0, 1], [2], [], [0, 7]])
    views = mean_viewpoints(visibility, centres)
    np.testing.assert_allclose(views[:2], [[1, 0, 10], [100, 100, 100]])
    assert np.isnan(views[2]).all()
    np.testing.assert_allclose(views[3], [0, 0, 10])  # index 7 is not a known image: ignored
    dense = np.array([[0.0, 0, 0], [50, 50, 0], [0, 50, 0], [50, 0, 0]])
    lidar = np.array([[1.0, 1, 0], [0, 49, 0]])
    np.testing.assert_allclose(lidar_viewpoints(lidar, dense, views), [[1, 0, 10], [0, 49, 1000]])
