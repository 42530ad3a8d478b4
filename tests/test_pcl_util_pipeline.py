"""`--pcl_util` on the tiny scene's pipeline: pcl_util's programs against rdc's own code.

On the session's tiny workspace (`tiny_partial_workspace`, made by rdc's own code): step 8's
registration by CloudSOR + CloudRegistrator against rdc's from the same start, step 9 with
CreateVisFile's files against the workspace's own, and the lidar steps (1, 8 to 11) run
again with `--pcl_util`, scored against the truth as the workspace's own run is. Skipped,
saying why, where pcl_util cannot be built (no cmake or PCL).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rdc.formats.cloud_io import read_ply
from rdc.formats.mesh import read_mesh
from rdc.formats.vis import read_vis
from rdc.gt.step import run_occlusion_mesh
from rdc.layout import Layout
from rdc.lidar.pcl_util import CloudRegistrator, SimpleRegistration
from rdc.lidar.registration import rdc_registration
from rdc.options import PipelineOptions
from rdc.pipelines import step_context
from tests.conftest import TINY_PIPELINE_FLAGS, PartialWorkspace

PROJECT_ROOT = Path(__file__).resolve().parents[1]
MESH_RESOLUTION_M = 0.2
"""`--mesh_resolution` of the workspace's run (the default)."""


def _layout(partial: PartialWorkspace) -> Layout:
    return Layout.from_folders(partial.input, partial.workspace, partial.raw, partial.converted)


def _differences(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> dict[str, float]:
    """Two similarities compared: translations (at the origin, the lidar's centroid), rotation
    (deg), scale, and how far apart they put `points` (median, largest)."""
    scale_a, scale_b = (float(np.cbrt(np.linalg.det(m[:3, :3]))) for m in (a, b))
    rotation = Rotation.from_matrix(a[:3, :3] / scale_a).inv() * Rotation.from_matrix(
        b[:3, :3] / scale_b
    )
    moved_a = points @ a[:3, :3].T + a[:3, 3]
    moved_b = points @ b[:3, :3].T + b[:3, 3]
    apart = np.linalg.norm(moved_a - moved_b, axis=1)
    return {
        "translation_m": float(np.linalg.norm(a[:3, 3] - b[:3, 3])),
        "rotation_deg": float(np.degrees(rotation.magnitude())),
        "scale": abs(scale_b / scale_a - 1),
        "median_m": float(np.median(apart)),
        "largest_m": float(apart.max()),
    }


@pytest.mark.slow
def test_cloud_registrator_matches_rdcs_registration_on_the_tiny_scene(
    tiny_partial_workspace: PartialWorkspace, pcl_util_build: Path, tmp_path: Path
) -> None:
    layout = _layout(tiny_partial_workspace)  # read only
    workspace = layout.workspace
    start = np.eye(4)  # the georegistered start, step 8's first
    ours = rdc_registration(workspace.georef_dense_ply, workspace.lidar_mlp, PipelineOptions().SOR)(
        start
    )
    k, std = PipelineOptions().SOR
    register = SimpleRegistration(
        pcl_util_build, workspace.georef_dense_ply, workspace.lidar_mlp, int(k), std, tmp_path
    )
    theirs = register(start)
    points = read_ply(workspace.georef_dense_ply).xyz.astype(np.float64)
    found = _differences(ours.target_from_source, theirs.target_from_source, points)
    # CloudRegistrator with its own finest voxel (its spacing estimate, not rdc's sample's)
    used = register.registrator
    own_voxel = CloudRegistrator(pcl_util_build, used.georef_ply, used.lidar_ply, tmp_path)
    alone = _differences(ours.target_from_source, own_voxel(start).target_from_source, points)
    register.close()
    print(
        f"tiny scene, {len(points)} reconstructed points: CloudRegistrator against rdc: "
        f"{1000 * found['translation_m']:.3f} mm, {found['rotation_deg']:.5f} deg, scale "
        f"{found['scale']:.1e}, points {1000 * found['median_m']:.3f} mm apart (median, largest "
        f"{1000 * found['largest_m']:.3f}); inliers {100 * theirs.inlier_fraction:.1f} % (rdc "
        f"{100 * ours.inlier_fraction:.1f} %); with its own voxel: "
        f"{1000 * alone['translation_m']:.1f} mm, {alone['rotation_deg']:.4f} deg"
    )
    # Measured 2026-12-17 on two runs of the fixture (4528 and 4578 points): 0.003 and 0.055
    # mm, 1e-5 and 8e-5 deg (largest 0.02 and 0.55 mm) on rdc's pyramid; with its own voxel
    # (0.3 % finer) 16 and 33 mm, 0.026 and 0.062 deg: this sparse cloud's registration moves
    # by centimetres with the voxel, which is why step 8 gives CloudRegistrator rdc's.
    # The points' largest displacement: CloudRegistrator works on float32 points, rdc on
    # float64, and this sparse cloud's optimum jumps by millimetres when a few pairs cross
    # the robust loss's cutoff. On a fixture of 2026-12-25 (4651 points) CloudRegistrator
    # was 1.7 mm from rdc (finest level 74.6 % inliers against 74.7 %), and rdc itself moved
    # 0.02, 0.03, 0.09 and 1.8 mm with 8 micrometres of noise on its points (float32's step
    # at 100 m; four draws), while its start (1 cm, 0.01 deg off) and its iteration limit
    # (50 to 120) moved it by nothing. A CI fixture of 2026-12-17 gave 10.6 mm; the bound
    # is 2.5 times that, with the translation and rotation held within 1 cm and 0.05 deg.
    assert found["translation_m"] < 0.01 and found["rotation_deg"] < 0.05
    assert found["largest_m"] < 0.025 and found["scale"] < 1e-4
    assert alone["translation_m"] < 0.1 and alone["rotation_deg"] < 0.25
    assert theirs.inlier_fraction == pytest.approx(ours.inlier_fraction, abs=0.01)


def _nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point of `a` to the nearest of `b`."""
    return cKDTree(b).query(a, k=1, workers=-1)[0]


@pytest.mark.slow
def test_step_9_with_create_vis_file_makes_the_same_mesh(
    tiny_partial_workspace: PartialWorkspace, pcl_util_build: Path, tmp_path: Path
) -> None:
    original = _layout(tiny_partial_workspace).workspace
    copy = tiny_partial_workspace.copy(tmp_path)
    layout = _layout(copy)
    workspace = layout.workspace
    for name in ("fused.ply", "fused.ply.vis"):
        (workspace.dense / name).unlink()
    workspace.occlusion_mesh.unlink()
    options = PipelineOptions(
        input_folder=copy.input,
        workspace=copy.workspace,
        raw_output_folder=copy.raw,
        converted_output_folder=copy.converted,
        mesh_resolution=MESH_RESOLUTION_M,
        splats=False,  # after the mesh, and made from it: not what is compared
        reconstruction_splats=False,
        pcl_util=pcl_util_build,
    )
    outputs = run_occlusion_mesh(step_context("occlusion_mesh", options, layout))
    fused = workspace.dense / "fused.ply"
    assert fused in outputs and Path(f"{fused}.vis") in outputs
    cloud = read_ply(fused)
    visibility = read_vis(Path(f"{fused}.vis"), expected_points=len(cloud))
    reference = read_ply(original.dense / "fused.ply")
    reference_vis = read_vis(original.dense / "fused.ply.vis")
    same_rows = np.mean(
        [np.array_equal(visibility.of(i), reference_vis.of(i)) for i in range(len(visibility))]
    )
    identical = fused.read_bytes() == (original.dense / "fused.ply").read_bytes()
    mesh, reference_mesh = read_mesh(workspace.occlusion_mesh), read_mesh(original.occlusion_mesh)
    there = _nearest(mesh.vertices.astype(np.float64), reference_mesh.vertices.astype(np.float64))
    back = _nearest(reference_mesh.vertices.astype(np.float64), mesh.vertices.astype(np.float64))
    print(
        f"CreateVisFile on the tiny workspace: {len(cloud)} points (rdc {len(reference)}), "
        f"fused.ply {'identical' if identical else 'different'}, {100 * same_rows:.3f} % of the "
        f".vis rows the same; mesh {len(mesh)} triangles (rdc {len(reference_mesh)}), vertices "
        f"within {1000 * max(there.max(), back.max()):.3f} mm of the other mesh's (99.9 %: "
        f"{1000 * max(np.percentile(there, 99.9), np.percentile(back, 99.9)):.3f} mm)"
    )
    # Both paths mesh the float32 points fused.ply holds, so the meshes differ only by
    # Poisson's threads summing in a varying order (rdc.gt.occlusion_mesh.POISSON_THREADS):
    # vertices 0.008 mm apart at the 99.9th percentile and 2 of 569,074 triangles kept in one
    # and not the other at the trimming's edge (their vertices up to 98 mm from the other
    # mesh's; 217 mm once, when one path meshed float64 points), measured 2026-12-25.
    assert len(cloud) == len(reference) and same_rows >= 0.999
    np.testing.assert_allclose(cloud.xyz, reference.xyz, atol=1e-4)
    assert abs(len(mesh) - len(reference_mesh)) <= 0.0005 * len(reference_mesh)
    assert max(np.percentile(there, 99.9), np.percentile(back, 99.9)) < 1e-4


def _scores(truth: Path, dataset: Path) -> dict[str, Any]:
    from rdc.synthetic.evaluate import evaluate

    overall: dict[str, Any] = evaluate(truth, dataset)["overall"]
    return overall


@pytest.mark.slow
def test_the_lidar_steps_with_pcl_util_are_as_accurate(
    tiny_scene: Path,
    tiny_partial_workspace: PartialWorkspace,
    pcl_util_build: Path,
    tmp_path: Path,
) -> None:
    """Steps 1 and 8 to 11 (those `--pcl_util` changes; 2 to 7 do not read the lidar) run
    again with `--pcl_util` on a copy of the workspace, then scored against the truth."""
    copy = tiny_partial_workspace.copy(tmp_path)
    log = tmp_path / "pcl_util.log"
    command = [
        sys.executable, str(PROJECT_ROOT / "main_pipeline.py"), *copy.folder_args(),
        *TINY_PIPELINE_FLAGS, "--pcl_util", str(pcl_util_build),
        "--skip_step", "2", "3", "4", "5", "6", "7", "--log", str(log),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    ran = [line for line in log.read_text().splitlines() if "running: " in line]
    for program in ("CloudSOR", "CloudRegistrator", "CreateVisFile"):
        assert any(f"{pcl_util_build / program} " in line for line in ran), program
    for step in (1, 8, 9, 10, 11):
        line = next(x for x in result.stdout.splitlines() if x.startswith(f"  step {step:>2} "))
        assert ": done" in line, line

    with_pcl = _scores(tiny_scene / "truth", copy.converted / "dataset")
    without = _scores(tiny_scene / "truth", tiny_partial_workspace.converted / "dataset")
    figures = ("frames_with_depth", "density", "abs_rel_median", "outlier_rate", "ate_rmse_m")
    print(
        "tiny scene, lidar steps with --pcl_util / without: "
        + ", ".join(f"{name} {with_pcl[name]:.4g} / {without[name]:.4g}" for name in figures)
    )
    # The bounds of the run without (test_add_new_videos: median |rel| under 1 %, outliers
    # under 3.5 %), and no worse than it by more than its own noise.
    assert with_pcl["frames_with_depth"] >= without["frames_with_depth"] - 1
    assert with_pcl["abs_rel_median"] < 0.01 and with_pcl["outlier_rate"] < 0.035
    assert with_pcl["abs_rel_median"] <= without["abs_rel_median"] * 1.05 + 1e-4
    assert with_pcl["outlier_rate"] <= without["outlier_rate"] + 0.002
    assert with_pcl["density"] >= without["density"] - 0.01
    assert with_pcl["ate_rmse_m"] <= without["ate_rmse_m"] + 0.002
