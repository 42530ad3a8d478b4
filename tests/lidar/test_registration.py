"""Step 8: the reconstruction registered onto the lidar, by each method."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.meshlab import create_project, read_project
from rdc.gt.step import run_lidar_registration
from rdc.layout import Layout
from rdc.lidar.registration import check_similarity
from rdc.options import PipelineOptions, RegistrationMethod
from rdc.steps import Context
from tests.lidar.lidar_scene import perturbation, textured_scene


def _scene(tmp_path: Path, truth: np.ndarray) -> Layout:
    """A lidar scan, and a reconstruction cloud = `inverse(truth)` of the surfaces (+ noise)."""
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    workspace = layout.workspace
    lidar, _ = textured_scene(150_000, noise_m=0.015, seed=1)
    write_ply(workspace.lidar / "scan.ply", PointCloud(lidar.astype(np.float32)))
    create_project(workspace.lidar_mlp, [workspace.lidar / "scan.ply"])
    surface, _ = textured_scene(20_000, noise_m=0.02, seed=2)
    rng = np.random.default_rng(3)
    outliers = rng.uniform(surface.min(0) - 5, surface.max(0) + 5, (200, 3))
    points = np.vstack([surface, outliers])
    reconstruction = (points - truth[:3, 3]) @ np.linalg.inv(truth[:3, :3]).T
    write_ply(workspace.georef_dense_ply, PointCloud(reconstruction.astype(np.float32)))
    return layout


def _similarity(scale: float, angle_deg: float, shift: tuple[float, float, float]) -> np.ndarray:
    matrix = perturbation(angle_deg, (0.2, -0.4, 1.0), shift, np.array([20.0, 20.0, 0.0]))
    matrix[:3, :3] *= scale
    return matrix


def _errors(found: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Largest displacement over the scene (m), rotation error (deg), scale error."""
    corners = np.array([[x, y, z] for x in (0, 40) for y in (0, 40) for z in (-2, 8)], float)
    moved = corners @ found[:3, :3].T + found[:3, 3]
    expected = corners @ truth[:3, :3].T + truth[:3, 3]
    s_found, s_truth = np.cbrt(np.linalg.det(found[:3, :3])), np.cbrt(np.linalg.det(truth[:3, :3]))
    rotation = Rotation.from_matrix(found[:3, :3] / s_found).inv() * Rotation.from_matrix(
        truth[:3, :3] / s_truth
    )
    return (
        float(np.linalg.norm(moved - expected, axis=1).max()),
        float(np.degrees(rotation.magnitude())),
        abs(s_found / s_truth - 1),
    )


def test_simple_recovers_a_similarity(tmp_path: Path) -> None:
    truth = _similarity(1.01, 0.6, (0.4, -0.3, 0.2))
    layout = _scene(tmp_path, truth)
    outputs = run_lidar_registration(Context(PipelineOptions(SOR=(10, 3)), layout))
    found = np.loadtxt(layout.workspace.matrix_thorough)
    displacement, rotation_deg, scale_error = _errors(found, truth)
    assert displacement < 0.02 and rotation_deg < 0.1 and scale_error < 5e-4
    # aligned.mlp places the lidar in the reconstruction's frame: the inverse matrix.
    aligned = read_project(outputs[1]).meshes[0].project_from_mesh
    np.testing.assert_allclose(aligned @ found, np.eye(4), atol=1e-9)


def test_a_cloud_larger_than_the_icp_takes_is_registered_from_a_sample(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import rdc.lidar.registration as registration

    truth = _similarity(1.01, 0.6, (0.4, -0.3, 0.2))
    layout = _scene(tmp_path, truth)
    monkeypatch.setattr(registration, "MAX_REGISTRATION_POINTS", 5_000)
    with caplog.at_level(logging.INFO, logger="rdc.lidar.registration"):
        run_lidar_registration(Context(PipelineOptions(SOR=(10, 3)), layout))
    assert "5000 of its 20200 points used" in caplog.text
    displacement, rotation_deg, scale_error = _errors(
        np.loadtxt(layout.workspace.matrix_thorough), truth
    )
    assert displacement < 0.03 and rotation_deg < 0.1 and scale_error < 1e-3


def test_sample_rows_are_all_or_a_fixed_sorted_choice() -> None:
    from rdc.lidar.filtering import sample_rows

    np.testing.assert_array_equal(sample_rows(5, 10), np.arange(5))
    rows = sample_rows(1000, 100)
    assert len(rows) == len(set(rows.tolist())) == 100 and np.all(np.diff(rows) > 0)
    np.testing.assert_array_equal(rows, sample_rows(1000, 100))


def test_eth3d_recovers_a_rigid_offset(tmp_path: Path) -> None:
    truth = _similarity(1.0, 0.3, (0.2, 0.1, -0.1))
    layout = _scene(tmp_path, truth)
    options = PipelineOptions(registration_method=RegistrationMethod.ETH3D)
    run_lidar_registration(Context(options, layout))
    displacement, rotation_deg, _ = _errors(np.loadtxt(layout.workspace.matrix_thorough), truth)
    assert displacement < 0.03 and rotation_deg < 0.1


def test_unrelated_clouds_fail_loudly(tmp_path: Path) -> None:
    layout = _scene(tmp_path, np.eye(4))
    rng = np.random.default_rng(0)
    noise = rng.uniform(0, 40, (5000, 3))
    write_ply(layout.workspace.georef_dense_ply, PointCloud(noise.astype(np.float32)))
    with pytest.raises(RdcError, match="implausible from every start") as raised:
        run_lidar_registration(Context(PipelineOptions(), layout))
    assert "upstream, no georeferenced model" in str(raised.value)
    assert not layout.workspace.matrix_thorough.exists()


def test_a_start_far_off_is_tried_again_from_shifted_starts(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # a GPS bias of 8 m in height: too far for the ICP from the georegistered start
    truth = _similarity(1.0, 0.0, (0.0, 0.0, 8.0))
    layout = _scene(tmp_path, truth)
    caplog.set_level(logging.INFO, logger="rdc.lidar.registration")
    run_lidar_registration(Context(PipelineOptions(SOR=(10, 3)), layout))
    displacement, rotation_deg, _ = _errors(np.loadtxt(layout.workspace.matrix_thorough), truth)
    assert displacement < 0.02 and rotation_deg < 0.1
    assert "another start" in caplog.text


def test_interactive_uses_a_valid_matrix_and_refuses_others(tmp_path: Path) -> None:
    truth = _similarity(1.02, 1.0, (1.0, 2.0, 0.5))
    layout = _scene(tmp_path, truth)
    options = PipelineOptions(registration_method=RegistrationMethod.INTERACTIVE)
    with pytest.raises(RdcError, match="no registration matrix"):
        run_lidar_registration(Context(options, layout))  # not a terminal: no prompt
    np.savetxt(layout.workspace.matrix_thorough, truth)
    run_lidar_registration(Context(options, layout))
    np.testing.assert_allclose(np.loadtxt(layout.workspace.matrix_thorough), truth, atol=1e-12)
    sheared = truth.copy()
    sheared[0, 1] += 0.1
    np.savetxt(layout.workspace.matrix_thorough, sheared)
    with pytest.raises(RdcError, match="not a similarity"):
        run_lidar_registration(Context(options, layout))


def test_similarity_checks(tmp_path: Path) -> None:
    path = tmp_path / "m.txt"
    assert check_similarity(_similarity(2.0, 10, (1, 2, 3)), path) == pytest.approx(2.0)
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(RdcError, match="mirrors"):
        check_similarity(mirrored, path)
    bad_row = np.eye(4)
    bad_row[3, 0] = 1
    with pytest.raises(RdcError, match="last row"):
        check_similarity(bad_row, path)
