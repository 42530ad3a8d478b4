"""Ground truth on a scene with exact geometry: accuracy, occlusion, thin structures, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap
import pytest
from conftest import SceneWithOccluders

from rdc.depth_maps import read_depth_map
from rdc.gt.demo_scene import LABELS, render_truth
from rdc.gt.ground_truth import (
    FrameJob,
    GroundTruthOptions,
    GroundTruthRenderer,
    build_renderer,
    create_ground_truth,
    frame_jobs,
)

OPTIONS = GroundTruthOptions(tolerance_m=0.01, boundary_radius_m=0.06)
THIN = [LABELS.index(name) for name in ("pole", "post", "overhang")]


@pytest.fixture(scope="module")
def renderer(demo: SceneWithOccluders) -> GroundTruthRenderer:
    return build_renderer(demo.scene.lidar_xyz, [demo.mesh, demo.splats], OPTIONS)


@pytest.mark.parametrize("view", [0, 1, 2])
def test_depth_matches_the_true_geometry(
    demo: SceneWithOccluders, renderer: GroundTruthRenderer, view: int
) -> None:
    camera, pose = demo.scene.cameras[view]
    result = renderer.render(camera, pose[:, :3], pose[:, 3])
    true_depth, label = render_truth(demo.scene, camera, pose)
    gt = result.depth
    has_gt = np.isfinite(gt)
    assert has_gt.mean() > 0.1, "too few ground-truth pixels"
    with np.errstate(invalid="ignore"):
        relative = np.where(np.isfinite(true_depth), np.abs(gt - true_depth) / true_depth, np.inf)
    relative = relative[has_gt]  # sky pixels with a depth count as wrong
    assert (relative < 0.05).mean() >= 0.99
    assert np.median(relative) < 0.01
    # never the background through thin structures, the overhang or behind the box
    background = has_gt & (gt > true_depth * 1.05)
    assert not background[label > 0].any()
    assert not background[np.isin(label, THIN)].any()
    # the occlusion depth itself follows the true surface
    both = np.isfinite(true_depth)
    occlusion_ok = np.abs(result.occlusion[both] - true_depth[both]) < 0.05 * true_depth[both]
    assert occlusion_ok.mean() > 0.97


def test_both_camera_models_are_exercised(demo: SceneWithOccluders) -> None:
    models = {camera.model_name for camera, _ in demo.scene.cameras}
    assert {"PINHOLE", "OPENCV"} <= models


def test_nothing_below_the_pole_top_is_seen_through_it(
    demo: SceneWithOccluders, renderer: GroundTruthRenderer
) -> None:
    camera = pycolmap.Camera(model="PINHOLE", width=40, height=30, params=[3000, 3000, 20, 15])
    # straight down the pole's axis from 16 m above its top: 15 pixels of pole top, then ground
    pose = np.column_stack([np.diag([1.0, -1.0, -1.0]), [1.0, 0.0, 20.0]])
    result = renderer.render(camera, pose[:, :3], pose[:, 3])
    _, label = render_truth(demo.scene, camera, pose)
    on_pole = label == LABELS.index("pole")
    assert on_pole.sum() > 100
    depth = result.depth[on_pole]
    assert np.all(~np.isfinite(depth) | (np.abs(depth - 16.0) < 0.1))


def _reconstruction(demo: SceneWithOccluders) -> pycolmap.Reconstruction:
    reconstruction = pycolmap.Reconstruction()
    cameras = {}
    for i, (camera, pose) in enumerate(demo.scene.cameras, start=1):
        if camera.camera_id not in cameras:
            reconstruction.add_camera_with_trivial_rig(camera)
            cameras[camera.camera_id] = camera
        image = pycolmap.Image(
            name=f"Videos/320x240/demo/demo_{i:05d}.jpg", camera_id=camera.camera_id, image_id=i
        )
        reconstruction.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pose))
    return reconstruction


def test_parallel_files_match_in_process(
    demo: SceneWithOccluders, renderer: GroundTruthRenderer, tmp_path: Path
) -> None:
    jobs = frame_jobs(_reconstruction(demo))
    assert [job.file_name for job in jobs] == [f"demo_{i:05d}.jpg.gz" for i in (1, 2, 3)]
    written = create_ground_truth(jobs, renderer, tmp_path / "gt", tmp_path / "occ", workers=2)
    assert [p.name for p in written] == [job.file_name for job in jobs]
    for job, path in zip(jobs, written, strict=True):
        expected = renderer.render_job(job)
        depth = read_depth_map(path, job.camera.width, job.camera.height)
        np.testing.assert_array_equal(depth, expected.depth)
        occlusion = read_depth_map(tmp_path / "occ" / path.name, job.camera.width, 240)
        np.testing.assert_array_equal(np.isfinite(occlusion), np.isfinite(expected.occlusion))
        finite = np.isfinite(occlusion)
        change = np.abs(occlusion[finite] - expected.occlusion[finite]) / expected.occlusion[finite]
        assert change.max() < 2.0**-11


def test_rescaled_output(demo: SceneWithOccluders, renderer: GroundTruthRenderer) -> None:
    jobs = frame_jobs(_reconstruction(demo), width=160)
    assert {(job.camera.width, job.camera.height) for job in jobs} == {(160, 120)}
    half = renderer.render_job(jobs[0])
    assert half.depth.shape == (120, 160) and np.isfinite(half.depth).mean() > 0.1


def test_job_file_names_must_be_unique(renderer: GroundTruthRenderer, tmp_path: Path) -> None:
    job = frame_jobs(_reconstruction_single())[0]
    twin = FrameJob("other/" + Path(job.name).name, job.camera, job.rotation, job.translation)
    with pytest.raises(Exception, match="share a file name"):
        create_ground_truth([job, twin], renderer, tmp_path)


def _reconstruction_single() -> pycolmap.Reconstruction:
    reconstruction = pycolmap.Reconstruction()
    camera = pycolmap.Camera(
        camera_id=1, model="PINHOLE", width=20, height=10, params=[10, 10, 10, 5]
    )
    reconstruction.add_camera_with_trivial_rig(camera)
    image = pycolmap.Image(name="a/x.jpg", camera_id=1, image_id=1)
    reconstruction.add_image_with_trivial_frame(image, pycolmap.Rigid3d())
    return reconstruction
