"""Robust point-to-plane ICP and multi-scan alignment of a MeshLab project."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lidar_scene import perturbation, textured_scene
from scipy.spatial.transform import Rotation

from rdc.cli.align_scans import main as align_main
from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.meshlab import create_project, read_project
from rdc.lidar.align_scans import align_scans
from rdc.lidar.icp import IcpOptions, RobustLoss, apply_transform, icp

NOISE_M = 0.015


def _errors(residual: np.ndarray, at: np.ndarray) -> tuple[float, float]:
    """Rotation (deg) and displacement at `at` (m) of a transform that should be identity."""
    angle = float(np.degrees(np.linalg.norm(Rotation.from_matrix(residual[:3, :3]).as_rotvec())))
    shift = float(np.linalg.norm(apply_transform(residual, at[None])[0] - at))
    return angle, shift


@pytest.fixture(scope="module")
def two_scans() -> tuple[np.ndarray, np.ndarray]:
    """Two scans of one scene (independent samples, 1.5 cm noise) overlapping on x 13..27 m."""
    a, _ = textured_scene(150_000, noise_m=NOISE_M, seed=11)
    b, _ = textured_scene(150_000, noise_m=NOISE_M, seed=12)
    return a[a[:, 0] < 27], b[b[:, 0] > 13]


def test_icp_recovers_a_known_offset(two_scans: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = two_scans
    centre = b.mean(axis=0)
    moved_from_true = perturbation(1.0, (0.3, 0.2, 1.0), (0.3, -0.2, 0.1), centre)
    result = icp(apply_transform(moved_from_true, b), a)
    angle, shift = _errors(result.target_from_source @ moved_from_true, centre)
    print(f"ICP: {angle:.4f} deg, {shift * 1000:.2f} mm, rms {result.rms_residual_m:.4f} m")
    assert angle < 0.05 and shift < 0.005
    assert result.rms_residual_m < 2 * NOISE_M and 0.4 < result.inlier_fraction <= 1.0
    assert len(result.levels) == 5 and result.levels[0].voxel_m > result.levels[-1].voxel_m
    assert abs(result.scale - 1) < 1e-12


@pytest.mark.parametrize("loss", [RobustLoss.HUBER, RobustLoss.CAUCHY])
def test_other_losses_converge(two_scans: tuple[np.ndarray, np.ndarray], loss: RobustLoss) -> None:
    a, b = two_scans[0][::2], two_scans[1][::2]
    centre = b.mean(axis=0)
    moved_from_true = perturbation(0.5, (0, 0, 1.0), (0.1, 0.1, -0.05), centre)
    result = icp(apply_transform(moved_from_true, b), a, options=IcpOptions(loss=loss))
    angle, shift = _errors(result.target_from_source @ moved_from_true, centre)
    assert angle < 0.05 and shift < 0.005


def test_sim3_recovers_scale(two_scans: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = two_scans
    centre = b.mean(axis=0)
    moved_from_true = perturbation(0.5, (1.0, 0, 1.0), (0.2, 0.0, 0.1), centre)
    moved_from_true[:3, :] *= 1.02  # 2 % scale error, as a reconstruction may have
    result = icp(apply_transform(moved_from_true, b), a, options=IcpOptions(with_scale=True))
    assert abs(result.scale * 1.02 - 1) < 2e-4
    residual = result.target_from_source @ moved_from_true
    assert np.abs(apply_transform(residual, b) - b).max() < 0.01


def test_a_level_stops_once_its_updates_are_a_ten_thousandth_of_its_voxel(
    two_scans: tuple[np.ndarray, np.ndarray],
) -> None:
    """The stopping rule (`level_tolerance`) ends each level where its updates no longer
    move the points by a ten-thousandth of its voxel: far fewer iterations than the
    absolute tolerances alone, and an answer micrometres from theirs."""
    a, b = two_scans
    centre = b.mean(axis=0)
    moved_from_true = perturbation(1.0, (0.3, 0.2, 1.0), (0.3, -0.2, 0.1), centre)
    source = apply_transform(moved_from_true, b)
    relative = icp(source, a, options=IcpOptions(with_scale=True))
    absolute = icp(source, a, options=IcpOptions(with_scale=True, level_tolerance=0.0))
    iterations = [level.iterations for level in relative.levels]
    before = [level.iterations for level in absolute.levels]
    print(f"iterations per level: {iterations} against {before}")
    assert sum(iterations) < 0.8 * sum(before)
    assert all(n <= m for n, m in zip(iterations, before, strict=True))
    corners = np.array([b.min(axis=0), b.max(axis=0)])
    moved = apply_transform(relative.target_from_source, corners)
    assert np.abs(moved - apply_transform(absolute.target_from_source, corners)).max() < 1e-4
    assert abs(relative.scale - absolute.scale) < 1e-5
    angle, shift = _errors(relative.target_from_source @ moved_from_true, centre)
    assert angle < 0.05 and shift < 0.005


def _project_of_scans(folder: Path, scans: list[np.ndarray]) -> Path:
    paths = []
    for i, scan in enumerate(scans):
        paths.append(
            write_ply(folder / "Lidar" / f"scan{i}.ply", PointCloud(xyz=scan.astype(np.float32)))
        )
    mlp = folder / "lidar.mlp"
    create_project(mlp, paths)
    return mlp


def test_align_scans_recovers_the_second_scan(
    tmp_path: Path, two_scans: tuple[np.ndarray, np.ndarray]
) -> None:
    a, b = two_scans
    centre = b.mean(axis=0)
    file_from_true = perturbation(1.0, (0.3, 0.2, 1.0), (0.3, -0.2, 0.1), centre)
    mlp = _project_of_scans(tmp_path, [a, apply_transform(file_from_true, b)])
    out = tmp_path / "aligned.mlp"
    alignments = align_scans(mlp, out, number_of_scales=5)
    project = read_project(out)
    np.testing.assert_array_equal(project.meshes[0].project_from_mesh, np.eye(4))
    assert alignments[0].icp is None and alignments[1].icp is not None
    angle, shift = _errors(project.meshes[1].project_from_mesh @ file_from_true, centre)
    print(f"align_scans: {angle:.4f} deg, {shift * 1000:.2f} mm")
    assert angle < 0.05 and shift < 0.005


def test_align_scans_cli(
    tmp_path: Path, two_scans: tuple[np.ndarray, np.ndarray], capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = two_scans[0][::3], two_scans[1][::3]
    centre = b.mean(axis=0)
    file_from_true = perturbation(0.3, (0, 0, 1.0), (0.05, 0.1, 0.0), centre)
    mlp = _project_of_scans(tmp_path, [a, apply_transform(file_from_true, b)])
    argv = ["-i", str(mlp), "-o", str(mlp), "--number_of_scales", "4", "--passes", "2"]
    assert align_main(argv) == 0
    assert "scan1.ply: residual" in capsys.readouterr().out
    project = read_project(mlp)
    angle, shift = _errors(project.meshes[1].project_from_mesh @ file_from_true, centre)
    assert angle < 0.05 and shift < 0.005


def test_scans_that_do_not_overlap_are_refused(tmp_path: Path) -> None:
    a, _ = textured_scene(20_000, seed=1)
    mlp = _project_of_scans(tmp_path, [a, a + np.array([500.0, 0.0, 0.0])])
    with pytest.raises(RdcError, match=r"could not align scan1\.ply"):
        align_scans(mlp, tmp_path / "out.mlp", number_of_scales=2)
    assert not (tmp_path / "out.mlp").exists()
