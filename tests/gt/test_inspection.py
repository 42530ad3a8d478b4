"""`--inspect_dataset`: lidar points drawn over sampled frames (`rdc.gt.inspection`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

import rdc.gt.occluders as occluders
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.mesh import TriangleMesh
from rdc.formats.meshlab import create_project
from rdc.formats.vis import Visibility, write_vis
from rdc.gt.ground_truth import CameraSpec, FrameJob
from rdc.gt.inspection import (
    InspectionOptions,
    Inspector,
    depth_colors,
    depth_range,
    sample_evenly,
    subsample_points,
)
from rdc.gt.step import run_ground_truth, run_lidar_registration, run_occlusion_mesh
from rdc.layout import Layout
from rdc.options import NormalsMethod, PipelineOptions, RegistrationMethod
from rdc.pipelines import step_context
from tests.gt.demo_scene import DemoScene, make_scene, render_truth

W, H = 320, 240


def _pinhole() -> pycolmap.Camera:
    return pycolmap.Camera(
        camera_id=1, model="PINHOLE", width=W, height=H, params=np.array([200.0, 200, 160, 120])
    )


def _opencv() -> pycolmap.Camera:
    params = [0.7 * W, 0.72 * W, 0.52 * W, 0.48 * H, -0.2, 0.03, 0.001, -0.0005]
    return pycolmap.Camera(camera_id=2, model="OPENCV", width=W, height=H, params=np.array(params))


def _job(camera: pycolmap.Camera, name: str = "Videos/320x240/v/v_00001.jpg") -> FrameJob:
    return FrameJob(name, CameraSpec.of(camera), np.eye(3), np.zeros(3))


def test_sample_evenly_keeps_first_and_last() -> None:
    items = list(range(20))
    chosen = sample_evenly(items, 8)
    assert len(chosen) == 8 and chosen[0] == 0 and chosen[-1] == 19
    assert chosen == sorted(set(chosen))
    assert sample_evenly(items[:5], 8) == items[:5]
    assert sample_evenly(items, 0) == [] and sample_evenly([], 3) == []


def test_subsampling_keeps_about_the_asked_number() -> None:
    xyz = np.random.default_rng(0).normal(size=(100_000, 3))
    assert len(subsample_points(xyz, 200_000)) == 100_000
    assert abs(len(subsample_points(xyz, 10_000)) - 10_000) < 500


def test_colours_run_from_red_near_to_blue_far() -> None:
    near, far = 10.0, 50.0
    red, blue = depth_colors(np.array([near, far]), near, far)
    assert red[2] > red[0] and blue[0] > blue[2]  # BGR
    assert (depth_colors(np.array([1.0]), near, far) == red).all()  # clipped
    assert depth_range(np.full((4, 4), np.inf)) == (0.0, 1.0)


@pytest.mark.parametrize("make_camera", [_pinhole, _opencv])
def test_points_land_on_their_pixel_in_their_depth_colour(
    make_camera: Callable[[], pycolmap.Camera],
) -> None:
    camera = make_camera()
    # camera frame = world frame (identity pose); points well apart, off the title band
    points = np.array([[0.0, 0.0, 10.0], [2.0, -1.0, 20.0], [-1.2, 0.6, 4.0], [3.5, 2.8, 9.0]])
    inspection = Inspector.build(points).frame(_job(camera), None)
    assert len(inspection.panels) == 2 and inspection.points_passing is None
    image, drawn = inspection.panels
    assert image.shape == drawn.shape == (H, W, 3)
    assert inspection.image.shape[1] == 2 * W and inspection.image.shape[0] > H
    near, far = inspection.depth_range
    uv = np.asarray(camera.img_from_cam(points))
    for (u, v), z in zip(uv, points[:, 2], strict=True):
        col, row = int(np.floor(u)), int(np.floor(v))
        expected = depth_colors(np.array([z]), near, far)[0]
        assert (drawn[row, col] == expected).all(), (u, v, z)
        assert (inspection.image[row, W + col] == expected).all()
    assert inspection.points_drawn == len(points)
    # elsewhere the image (black: no image file) shows through
    assert (drawn[H - 5, 5] == 0).all() and (image[H // 2, W // 2] == 0).all()
    if camera.model_name == "OPENCV":
        # the corner point is drawn where the distortion puts it, not where a pinhole would
        fx, fy, cx, cy = camera.params[:4]
        x, y, z = points[3]
        assert np.hypot(fx * x / z + cx - uv[3, 0], fy * y / z + cy - uv[3, 1]) > 3


def test_occluded_points_are_dropped_from_the_last_panel() -> None:
    # a wall 8 m ahead covering the image centre (x, y in [-2, 2])
    wall = TriangleMesh(
        np.array([[-2.0, -2, 8], [2, -2, 8], [2, 2, 8], [-2, 2, 8]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    behind, on_wall = [0.0, 0.0, 10.0], [0.8, 0.8, 8.0]
    inspection = Inspector.build(np.array([behind, on_wall]), [wall]).frame(_job(_pinhole()), None)
    assert len(inspection.panels) == 4
    _, drawn, occlusion, passing = inspection.panels
    centre, wall_pixel = (120, 160), (140, 180)  # (row, col): 200 * 0.8 / 8 + 160 = 180
    assert drawn[centre].any() and drawn[wall_pixel].any()
    assert not passing[centre].any()  # behind the wall: hidden
    assert (passing[wall_pixel] == drawn[wall_pixel]).all()  # on the wall: kept
    assert inspection.points_passing == 1
    # the occlusion depth is drawn over the wall only
    assert occlusion[120, 160].any() and not occlusion[20, 300].any()
    assert inspection.image.shape[:2][1] == 2 * W and inspection.image.shape[0] > 2 * H


def test_write_reads_images_resizes_and_replaces_the_folder(tmp_path: Path) -> None:
    root = tmp_path / "img"
    jobs = [_job(_pinhole(), f"Videos/320x240/v/v_{i:05d}.jpg") for i in range(1, 21)]
    for job in jobs[::2]:  # only every other image is on disk, at twice the size
        path = root / job.name
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), np.full((2 * H, 2 * W, 3), 200, np.uint8))
    out = tmp_path / "inspection" / "3_v"
    out.mkdir(parents=True)
    (out / "stale.png").write_bytes(b"old")
    points = np.array([[0.0, 0.0, 10.0]])
    written = Inspector.build(points, options=InspectionOptions(max_frames=4)).write(
        jobs, [tmp_path / "missing", root], out
    )
    assert [p.name for p in written] == [
        "01_v_00001.png",
        "02_v_00007.png",
        "03_v_00013.png",
        "04_v_00019.png",
    ]
    assert sorted(out.iterdir()) == sorted(written)
    image = cv2.imread(str(written[0]))
    assert image.shape[1] == 2 * W
    assert (image[H - 5, 5] == 200).all()  # the image, resized to the camera's size


def test_wide_images_are_drawn_at_max_width() -> None:
    camera = pycolmap.Camera(
        camera_id=1,
        model="PINHOLE",
        width=4000,
        height=3000,
        params=np.array([2500.0, 2500, 2000, 1500]),
    )
    inspection = Inspector.build(np.array([[0.0, 0.0, 10.0]])).frame(_job(camera), None)
    assert inspection.panels[0].shape == (1200, 1600, 3)
    assert inspection.panels[1][600, 800].any()


# --------------------------------------------------------------------------- step hooks


def _workspace(tmp_path: Path, inspect: bool) -> tuple[PipelineOptions, Layout, DemoScene]:
    """Steps 8-10's inputs from the demo scene: lidar, dense cloud, models, images."""
    scene = make_scene(density_per_m2=60.0)
    layout = Layout.from_folders(
        tmp_path / "Input", tmp_path / "Workspace", tmp_path / "Raw", tmp_path / "Converted"
    )
    workspace, raw = layout.workspace, layout.raw
    scan = workspace.lidar / "scan.ply"
    write_ply(scan, PointCloud(xyz=scene.lidar_xyz.astype(np.float32)))
    create_project(workspace.lidar_mlp, [scan])
    np.savetxt(workspace.matrix_thorough, np.eye(4))
    reconstruction = pycolmap.Reconstruction()
    for i, (camera, pose) in enumerate(scene.cameras, start=1):
        if not reconstruction.exists_camera(camera.camera_id):
            reconstruction.add_camera_with_trivial_rig(camera)
        name = f"Videos/320x240/demo/demo_{i:05d}.jpg"
        image = pycolmap.Image(name=name, camera_id=camera.camera_id, image_id=i)
        reconstruction.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pose))
        # an image a person can recognise: the objects' labels in grey levels
        _, label = render_truth(scene, camera, pose)
        picture = np.repeat((60 + 40 * (label + 1)).clip(0, 255).astype(np.uint8)[..., None], 3, 2)
        for img_root in (workspace.colmap_img_root, raw.colmap_img_root):
            (img_root / name).parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(img_root / name), picture)
    for folder in (workspace.georef_full, raw.video_models("320x240", "demo").final_model):
        folder.mkdir(parents=True)
        reconstruction.write(folder)
    dense = scene.lidar_xyz[::20]
    write_ply(workspace.georef_dense_ply, PointCloud(xyz=dense.astype(np.float32)))
    write_vis(
        Path(f"{workspace.georef_dense_ply}.vis"), Visibility.from_lists([[0, 1, 2]] * len(dense))
    )
    options = PipelineOptions(
        input_folder=layout.input.root,
        workspace=workspace.root,
        raw_output_folder=raw.root,
        converted_output_folder=layout.converted.root,
        registration_method=RegistrationMethod.INTERACTIVE,
        normals_method=NormalsMethod.NEIGHBOURS,
        normals_neighbours=12,
        mesh_resolution=0.25,
        eth3d_splat_radius=0.05,
        inspect_dataset=inspect,
    )
    return options, layout, scene


@pytest.mark.parametrize("inspect", [False, True])
def test_steps_write_inspection_images_only_when_asked(
    tmp_path: Path, inspect: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    options, layout, scene = _workspace(tmp_path, inspect)
    # the scene's true surface as the occlusion mesh: Poisson meshing takes seconds
    monkeypatch.setattr(occluders, "poisson_occlusion_mesh", lambda *args: scene.mesh)
    folder = layout.workspace.root / "inspection"
    run_lidar_registration(step_context("lidar_registration", options, layout))
    assert folder.exists() == inspect
    run_occlusion_mesh(step_context("occlusion_mesh", options, layout))
    run_ground_truth(step_context("ground_truth", options, layout))
    if not inspect:
        assert not folder.exists()
        return
    assert sorted(p.name for p in folder.iterdir()) == [
        "1_registration",
        "2_occlusion_mesh",
        "3_demo",
    ]
    for point, panels in (("1_registration", 2), ("2_occlusion_mesh", 4), ("3_demo", 4)):
        pngs = sorted((folder / point).glob("*.png"))
        assert [p.name for p in pngs] == [
            "01_demo_00001.png",
            "02_demo_00002.png",
            "03_demo_00003.png",
        ]
        image = cv2.imread(str(pngs[0]))
        rows = panels // 2
        assert image.shape[1] == 2 * W and image.shape[0] > rows * H
        # the lidar panel holds coloured points over the grey image
        lidar_panel = image[:H, W : 2 * W].astype(int)
        coloured = np.abs(lidar_panel[..., 2] - lidar_panel[..., 0]) > 60
        assert coloured.mean() > 0.05, point
