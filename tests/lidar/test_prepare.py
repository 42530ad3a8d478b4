"""Step 1 as one call: Input/Lidar -> Workspace/Lidar PLY files, centroid, lidar.mlp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lidar_scene import perturbation, textured_scene, write_las

from rdc.errors import RdcError
from rdc.formats.centroid import read_centroid
from rdc.formats.cloud_io import read_ply
from rdc.formats.meshlab import read_project
from rdc.lidar.icp import apply_transform
from rdc.lidar.normals import NormalsMethod
from rdc.lidar.prepare import find_lidar_inputs, prepare_lidar
from rdc.lidar.project_cloud import NormalsOptions, merge_project

ORIGIN = np.array([651_000.0, 6_862_000.0, 30.0])  # Lambert-93


def test_prepare_two_scans(tmp_path: Path) -> None:
    scene, _ = textured_scene(120_000, noise_m=0.01, seed=7)
    rng = np.random.default_rng(8)
    outliers = rng.uniform([0, 0, 20], [40, 40, 40], (50, 3))
    first = np.vstack([scene[scene[:, 0] < 27], outliers])
    second = scene[scene[:, 0] > 13][::2]
    centre = second.mean(axis=0)
    file_from_true = perturbation(0.5, (0, 0, 1.0), (0.1, -0.05, 0.02), centre)
    lidar_in = tmp_path / "Input" / "Lidar"
    lidar_in.mkdir(parents=True)
    write_las(
        lidar_in / "b_scan.laz", ORIGIN + apply_transform(file_from_true, second), crs="EPSG:2154"
    )
    write_las(lidar_in / "a_scan.las", ORIGIN + first, crs="EPSG:2154")
    inputs = find_lidar_inputs(lidar_in)
    assert [p.name for p in inputs] == ["a_scan.las", "b_scan.laz"]
    workspace = tmp_path / "Workspace"
    prepared = prepare_lidar(
        inputs,
        workspace / "Lidar",
        workspace / "lidar.mlp",
        system="epsg:2154",
        sor=(10, 3.0),
        pointcloud_resolution=None,
        pcl_util=None,
        centroid_path=workspace / "centroid.txt",
    )
    names = sorted(p.name for p in (workspace / "Lidar").iterdir())
    assert names == [
        "a_scan.ply", "a_scan_centroid.txt", "a_scan_filtered.ply",
        "b_scan.ply", "b_scan_centroid.txt", "b_scan_filtered.ply",
    ]  # fmt: skip
    centroid = read_centroid(workspace / "centroid.txt")
    np.testing.assert_allclose(centroid, ORIGIN + np.round(first, 3).mean(axis=0), atol=1e-3)
    filtered = read_ply(workspace / "Lidar" / "a_scan_filtered.ply")
    assert len(filtered) <= len(first) - 45  # the outliers are gone
    project = read_project(workspace / "lidar.mlp")
    assert [m.path.name for m in project.meshes] == ["a_scan_filtered.ply", "b_scan_filtered.ply"]
    assert prepared.alignments is not None
    # the second scan's matrix undoes the perturbation (in the world frame)
    world_from_true = np.eye(4)
    world_from_true[:3, 3] = ORIGIN - centroid
    file_from_world = world_from_true @ file_from_true @ np.linalg.inv(world_from_true)
    residual = project.meshes[1].project_from_mesh @ file_from_world
    at = centre + ORIGIN - centroid
    assert np.linalg.norm(apply_transform(residual, at[None])[0] - at) < 0.005

    merged = merge_project(
        workspace / "lidar.mlp",
        workspace / "Lidar" / "lidar_with_normals.ply",
        NormalsOptions(method=NormalsMethod.RADIUS, radius_m=0.5),
    )
    back = read_ply(workspace / "Lidar" / "lidar_with_normals.ply")
    assert back.normals is not None and len(back) == len(merged)
    assert (back.normals[:, 2] >= 0).all()  # no sensor known: oriented upwards
    np.testing.assert_allclose(np.linalg.norm(back.normals, axis=1), 1.0, atol=1e-5)


def test_single_cloud_gets_a_project_without_alignment(tmp_path: Path) -> None:
    scene, _ = textured_scene(5_000, seed=1)
    lidar_in = tmp_path / "Lidar"
    lidar_in.mkdir()
    write_las(lidar_in / "only.las", ORIGIN + scene)
    prepared = prepare_lidar(
        find_lidar_inputs(lidar_in),
        tmp_path / "out",
        tmp_path / "lidar.mlp",
        system=None,
        sor=None,
        pointcloud_resolution=0.5,
        pcl_util=None,
    )
    assert prepared.alignments is None
    assert [m.path.name for m in read_project(tmp_path / "lidar.mlp").meshes] == [
        "only_subsampled.ply"
    ]


def test_empty_lidar_folder(tmp_path: Path) -> None:
    with pytest.raises(RdcError, match="no point cloud"):
        find_lidar_inputs(tmp_path)


def test_pipeline_step_one(tmp_path: Path) -> None:
    from rdc.layout import Layout
    from rdc.lidar.step import run_lidar_preparation
    from rdc.options import PipelineOptions
    from rdc.pipelines import step_context

    scene, _ = textured_scene(5_000, seed=2)
    layout = Layout.from_folders(
        tmp_path / "in", tmp_path / "ws", tmp_path / "raw", tmp_path / "out"
    )
    layout.input.lidar.mkdir(parents=True)
    write_las(layout.input.lidar / "cloud.las", ORIGIN + scene, crs="EPSG:2154")
    written = run_lidar_preparation(step_context("lidar_preparation", PipelineOptions(), layout))
    assert layout.workspace.lidar_mlp in written
    assert all(p.exists() for p in written)
    assert (layout.workspace.lidar / "cloud_filtered.ply").is_file()
    assert sorted(p.name for p in layout.input.lidar.iterdir()) == ["cloud.las"]  # read-only
