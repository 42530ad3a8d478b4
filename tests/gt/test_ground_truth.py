"""Ground truth on a scene with exact geometry: accuracy, occlusion, thin structures, files.

The settings are `main_pipeline.py`'s defaults (`DEFAULTS`): the occlusion mesh alone
(the scene has no reconstruction, so no reconstruction splats), and the same with
`--splats` where a test is about thin structures. `python -m pytest
tests/gt/test_ground_truth.py -s -k accuracy` prints the figures of BENCHMARKS.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pycolmap
import pytest

from rdc.formats.depth_maps import read_depth_map
from rdc.gt.ground_truth import (
    FrameJob,
    GroundTruthRenderer,
    build_renderer,
    create_ground_truth,
    frame_jobs,
    ground_truth_settings,
)
from tests.gt.conftest import DEFAULTS, SceneWithOccluders
from tests.gt.demo_scene import LABELS, render_truth

# tolerance and band 0.01 m
OPTIONS = ground_truth_settings(DEFAULTS.max_occlusion_depth, DEFAULTS.eth3d_splat_radius)
THIN = [LABELS.index(name) for name in ("pole", "post", "overhang")]

#: Per view, measured (2026-12-17): share of ground-truth pixels more than 5 % off,
#: median |relative error|, pixels of background seen through the objects (through the
#: thin ones), share of the occlusion depth within 5 % of the true surface.
AT_DEFAULTS = {
    0: (0.0157, 0.00267, 243, 184, 0.983),
    1: (0.0129, 0.00253, 278, 254, 0.987),
    2: (0.0544, 0.00427, 575, 465, 0.930),
}
WITH_SPLATS = {
    0: (0.0049, 0.00255, 0, 0, 0.994),
    1: (0.0036, 0.00245, 0, 0, 0.993),
    2: (0.0091, 0.00374, 1, 1, 0.981),
}


@pytest.fixture(scope="module")
def renderer(demo: SceneWithOccluders) -> GroundTruthRenderer:
    """The occluders of a run with the default options: the occlusion mesh."""
    return build_renderer(demo.scene.lidar_xyz, [demo.mesh], OPTIONS)


@pytest.fixture(scope="module")
def splat_renderer(demo: SceneWithOccluders) -> GroundTruthRenderer:
    """The occluders with `--splats`, the option for thin structures (a mesh at 0.2 m
    cannot hold an 8 cm pole)."""
    return build_renderer(demo.scene.lidar_xyz, [demo.mesh, demo.splats], OPTIONS)


def _figures(demo: SceneWithOccluders, renderer: GroundTruthRenderer, view: int) -> dict[str, Any]:
    """The view's ground truth against the true geometry."""
    camera, pose = demo.scene.cameras[view]
    result = renderer.render(camera, pose[:, :3], pose[:, 3])
    true_depth, label = render_truth(demo.scene, camera, pose)
    gt = result.depth
    has_gt = np.isfinite(gt)
    with np.errstate(invalid="ignore"):
        relative = np.where(np.isfinite(true_depth), np.abs(gt - true_depth) / true_depth, np.inf)
    relative = relative[has_gt]  # sky pixels with a depth count as wrong
    background = has_gt & (gt > true_depth * 1.05)
    both = np.isfinite(true_depth)
    occlusion_ok = np.abs(result.occlusion[both] - true_depth[both]) < 0.05 * true_depth[both]
    return {
        "camera": camera.model_name,
        "coverage": float(has_gt.mean()),
        "outliers": float((relative >= 0.05).mean()),
        "median": float(np.median(relative)),
        "through_objects": int(background[label > 0].sum()),
        "through_thin": int(background[np.isin(label, THIN)].sum()),
        "occlusion_ok": float(occlusion_ok.mean()),
    }


def _check(figures: dict[str, Any], measured: tuple[float, float, int, int, float]) -> None:
    """At most twice the measured errors (and their share of wrong occlusion depth)."""
    print(
        f"{figures['camera']}: coverage {figures['coverage']:.1%}, within 5 % "
        f"{1 - figures['outliers']:.2%}, median {figures['median']:.3%}, background through "
        f"the objects {figures['through_objects']} px ({figures['through_thin']} through the "
        f"thin ones), occlusion depth within 5 % {figures['occlusion_ok']:.1%}"
    )
    outliers, median, through, thin, occlusion_ok = measured
    assert figures["coverage"] > 0.1, "too few ground-truth pixels"
    assert figures["outliers"] <= 2 * outliers
    assert figures["median"] <= 2 * median
    assert figures["through_objects"] <= 2 * through
    assert figures["through_thin"] <= 2 * thin
    assert 1 - figures["occlusion_ok"] <= 2 * (1 - occlusion_ok)


@pytest.mark.parametrize("view", [0, 1, 2])
def test_accuracy_at_the_defaults(
    demo: SceneWithOccluders, renderer: GroundTruthRenderer, view: int
) -> None:
    _check(_figures(demo, renderer, view), AT_DEFAULTS[view])


@pytest.mark.parametrize("view", [0, 1, 2])
def test_accuracy_with_splats(
    demo: SceneWithOccluders, splat_renderer: GroundTruthRenderer, view: int
) -> None:
    """`--splats`: the background hardly ever through the thin structures or the box."""
    figures = _figures(demo, splat_renderer, view)
    _check(figures, WITH_SPLATS[view])
    assert figures["outliers"] < 0.01


def test_both_camera_models_are_exercised(demo: SceneWithOccluders) -> None:
    models = {camera.model_name for camera, _ in demo.scene.cameras}
    assert {"PINHOLE", "OPENCV"} <= models


def test_nothing_below_the_pole_top_is_seen_through_it(
    demo: SceneWithOccluders, splat_renderer: GroundTruthRenderer
) -> None:
    """With `--splats` (the mesh alone lets the ground show through the 8 cm pole)."""
    camera = pycolmap.Camera(model="PINHOLE", width=40, height=30, params=[3000, 3000, 20, 15])
    # straight down the pole's axis from 16 m above its top: 15 pixels of pole top, then ground
    pose = np.column_stack([np.diag([1.0, -1.0, -1.0]), [1.0, 0.0, 20.0]])
    result = splat_renderer.render(camera, pose[:, :3], pose[:, 3])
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
