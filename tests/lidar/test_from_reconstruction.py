"""Step 8 of `main_pipeline_no_lidar.py`: the reconstruction's cloud, cleaned, as the lidar."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.meshlab import load_project_cloud, read_project, read_transform
from rdc.formats.registration_matrix import registration_scale
from rdc.layout import Layout
from rdc.lidar.from_reconstruction import (
    ScaleCheck,
    log_scale,
    prepare_reconstruction_cloud,
)
from rdc.lidar.step import run_reconstruction_cloud
from rdc.options import PipelineOptions
from rdc.pipelines import NO_LIDAR_STEPS, PIPELINE_STEPS, pipeline_steps, step_context
from rdc.steps import StepRunner

PROJECT_ROOT = Path(__file__).resolve().parents[2]


_STEP_8 = next(s for s in NO_LIDAR_STEPS if s.number == 8)


def _surface_with_outliers(n_outliers: int = 12) -> tuple[PointCloud, np.ndarray]:
    """A 40 x 40 grid at 10 cm (a little noise) plus far isolated points; (cloud, is_outlier)."""
    rng = np.random.default_rng(3)
    u, v = np.meshgrid(np.arange(40) * 0.1, np.arange(40) * 0.1)
    surface = np.column_stack([u.ravel(), v.ravel(), 0.02 * rng.standard_normal(u.size)])
    outliers = rng.uniform([-20, -20, 5], [20, 20, 30], size=(n_outliers, 3))
    xyz = np.vstack([surface, outliers]).astype(np.float32)
    colors = rng.integers(0, 255, size=(len(xyz), 3), dtype=np.uint8)
    normals = np.tile(np.array([0, 0, 1], dtype=np.float32), (len(xyz), 1))
    is_outlier = np.r_[np.zeros(len(surface), bool), np.ones(n_outliers, bool)]
    return PointCloud(xyz, colors=colors, normals=normals), is_outlier


def _layout(tmp_path: Path) -> Layout:
    return Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "raw", tmp_path / "c")


def test_sor_removes_the_injected_outliers_and_keeps_the_surface(tmp_path: Path) -> None:
    cloud, is_outlier = _surface_with_outliers()
    source = write_ply(tmp_path / "georef_dense.ply", cloud)
    prepared = prepare_reconstruction_cloud(
        source, tmp_path / "Lidar" / "f.ply", tmp_path / "a.mlp", tmp_path / "m.txt", (10, 3)
    )
    kept = read_ply(prepared.cloud)
    assert prepared.points_in == len(cloud.xyz)
    assert prepared.points_kept == len(kept.xyz) == int((~is_outlier).sum())
    np.testing.assert_array_equal(kept.xyz, cloud.xyz[~is_outlier])
    assert kept.colors is not None and kept.normals is not None  # attributes kept


def test_identity_project_and_matrix(tmp_path: Path) -> None:
    cloud, _ = _surface_with_outliers()
    source = write_ply(tmp_path / "georef_dense.ply", cloud)
    prepared = prepare_reconstruction_cloud(
        source, tmp_path / "Lidar" / "f.ply", tmp_path / "a.mlp", tmp_path / "m.txt", (10, 3)
    )
    project = read_project(prepared.aligned_mlp)
    assert len(project.meshes) == 1
    assert project.meshes[0].path == prepared.cloud.absolute()
    np.testing.assert_array_equal(project.meshes[0].project_from_mesh, np.eye(4))
    np.testing.assert_array_equal(read_transform(prepared.matrix), np.eye(4))
    assert registration_scale(prepared.matrix) == 1.0
    placed = load_project_cloud(prepared.aligned_mlp)
    np.testing.assert_array_equal(placed.xyz, read_ply(prepared.cloud).xyz)


def test_missing_cloud_and_bad_sor_are_explained(tmp_path: Path) -> None:
    paths = (tmp_path / "f.ply", tmp_path / "a.mlp", tmp_path / "m.txt")
    with pytest.raises(RdcError, match="no reconstruction point cloud") as missing:
        prepare_reconstruction_cloud(tmp_path / "none.ply", *paths, (10, 3))
    assert "step 7" in str(missing.value)
    source = write_ply(tmp_path / "georef_dense.ply", _surface_with_outliers()[0])
    with pytest.raises(RdcError, match="--SOR 0 3"):
        prepare_reconstruction_cloud(source, *paths, (0, 3))
    assert not any(p.exists() for p in paths)


def test_step_writes_where_steps_9_and_10_read(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    layout = _layout(tmp_path)
    workspace = layout.workspace
    cloud, is_outlier = _surface_with_outliers()
    write_ply(workspace.georef_dense_ply, cloud)
    with caplog.at_level(logging.WARNING):
        outputs = run_reconstruction_cloud(
            step_context(_STEP_8, PipelineOptions(SOR=(10.0, 3.0)), layout)
        )
    filtered = workspace.reconstruction_cloud
    assert outputs == [filtered, workspace.aligned_mlp, workspace.matrix_thorough]
    assert len(load_project_cloud(workspace.aligned_mlp).xyz) == int((~is_outlier).sum())
    # no georegistered model here: the log says the scale is not metric
    assert "NOT in metres" in caplog.text
    # the centroid is still the GPS one: nothing in Lidar/ looks like a lidar centroid
    assert not list(workspace.lidar.glob("*_centroid.txt"))


def test_step_is_resumable_through_the_runner(tmp_path: Path) -> None:
    layout = _layout(tmp_path)
    write_ply(layout.workspace.georef_dense_ply, _surface_with_outliers()[0])
    step = next(s for s in NO_LIDAR_STEPS if s.number == 8)
    options = PipelineOptions(SOR=(10.0, 3.0), resume_work=True)
    first = StepRunner([step], layout.workspace.state).run(options, layout)
    again = StepRunner([step], layout.workspace.state).run(options, layout)
    changed = StepRunner([step], layout.workspace.state).run(
        PipelineOptions(SOR=(10.0, 2.0), resume_work=True), layout
    )
    assert [r.status for r in (*first, *again, *changed)] == ["done", "already done", "done"]
    assert (layout.workspace.state / "steps" / "08_reconstruction_cloud.json").is_file()


def test_scale_precision_is_reported(caplog: pytest.LogCaptureFixture) -> None:
    check = ScaleCheck(references=40, median_error_m=1.5382, extent_m=70.0, spread_m=200.0)
    assert check.relative_precision == pytest.approx(0.005)
    with caplog.at_level(logging.WARNING):
        log_scale(check)
    assert "metres only as far as the georegistration's scale is right" in caplog.text
    assert "0.50 %" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        log_scale(ScaleCheck(references=2, median_error_m=1.0, extent_m=5.0, spread_m=3.0))
    assert "NOT in metres" in caplog.text


def test_no_lidar_steps_replace_steps_1_and_8_and_fuse_step_7_as_ground_truth() -> None:
    steps = pipeline_steps(lidar=False)
    assert steps is NO_LIDAR_STEPS
    assert [s.number for s in steps] == list(range(2, 12))
    by_number = {s.number: s for s in steps}
    assert by_number[8].key == "reconstruction_cloud" and by_number[8].options.recorded_names() == {
        "SOR"
    }
    assert by_number[8].resolve() is run_reconstruction_cloud
    main = {s.number: s for s in PIPELINE_STEPS}
    for number in (2, 3, 4, 5, 6, 9, 10, 11):
        assert by_number[number] is main[number]
    # step 7 is the same step, its cloud fused as the ground truth (`--dense_fusion_stride`)
    assert by_number[7] == replace(
        main[7], implementation="rdc.sfm.step:run_no_lidar_densification"
    )


def test_no_lidar_show_steps(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(
        [sys.executable, str(PROJECT_ROOT / "main_pipeline_no_lidar.py"), "--show_steps"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert "8) Reconstruction point cloud cleaning" in result.stdout
    assert "Lidar point cloud preparation" not in result.stdout
    assert "11) Dataset conversion" in result.stdout
    assert list(tmp_path.iterdir()) == []


def test_input_folder_without_lidar_is_accepted(tmp_path: Path) -> None:
    from rdc.validate import check_input_folder

    (tmp_path / "Input" / "Videos").mkdir(parents=True)
    (tmp_path / "Input" / "Videos" / "flight.mp4").write_bytes(b"")
    check_input_folder(tmp_path / "Input", lidar=False, vid_ext=(".mp4",), pic_ext=(".jpg",))
    with pytest.raises(RdcError, match="no Lidar folder"):
        check_input_folder(tmp_path / "Input", lidar=True, vid_ext=(".mp4",), pic_ext=(".jpg",))
