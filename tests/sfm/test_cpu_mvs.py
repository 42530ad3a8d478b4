"""Step 7's CPU multi-view stereo on a rendered scene with exact poses (`rendered_scene`):
the cloud against the true surface, its visibility, the sky masks, bad input."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest
from scipy.spatial import cKDTree

from rdc.errors import RdcError
from rdc.formats.cloud_io import read_ply
from rdc.formats.colmap_model import write_model
from rdc.formats.vis import read_vis
from rdc.layout import Layout
from rdc.options import DenseMethod, PipelineOptions, full_parser
from rdc.sfm.cpu_mvs import (
    MvsSettings,
    affine,
    choose_neighbours,
    dense_cloud,
    make_views,
    median_of_maps,
    smooth_map,
)
from rdc.sfm.step import run_densification
from rdc.steps import Context
from tests.sfm.rendered_scene import PLANES, RenderedScene, render_scene

SPARSE_POINTS = 400


def surface_z(xy: np.ndarray) -> np.ndarray:
    """The rendered pit's height at `xy` (N, 2): the upper envelope of its planes."""
    return np.max(xy[:, :1] * PLANES[:, 0] + xy[:, 1:2] * PLANES[:, 1] + PLANES[:, 2], axis=1)


def true_model(scene: RenderedScene, seed: int = 0) -> pycolmap.Reconstruction:
    """The scene's exact cameras and poses, and `SPARSE_POINTS` points of its surface
    observed by every view they project into (the sparse model step 6 would give)."""
    rec = pycolmap.Reconstruction()
    width, height = scene.size
    camera = pycolmap.Camera(
        camera_id=1, model="PINHOLE", width=width, height=height, params=scene.pinhole_params
    )
    rec.add_camera(camera)
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(camera.sensor_id)
    rec.add_rig(rig)
    rng = np.random.default_rng(seed)
    xy = rng.uniform([-3.5, -3.0], [3.5, 3.0], (SPARSE_POINTS, 2))
    points = np.column_stack([xy, surface_z(xy)])
    observations: list[list[tuple[int, int]]] = [[] for _ in points]
    for image_id, view in enumerate(scene.views, start=1):
        cam = points @ view.cam_from_world_r.T + view.cam_from_world_t
        uv = cam[:, :2] / cam[:, 2:] * scene.focal + np.array([width, height]) / 2
        inside = (uv[:, 0] > 0) & (uv[:, 0] < width) & (uv[:, 1] > 0) & (uv[:, 1] < height)
        image = pycolmap.Image(name=view.name, camera_id=1, image_id=image_id)
        image.points2D = pycolmap.Point2DList([pycolmap.Point2D(p) for p in uv[inside]])
        for n, p in enumerate(np.nonzero(inside)[0]):
            observations[p].append((image_id, n))
        frame = pycolmap.Frame(frame_id=image_id, rig_id=1)
        frame.add_data_id(image.data_id)
        rotation = pycolmap.Rotation3d(view.cam_from_world_r)
        frame.rig_from_world = pycolmap.Rigid3d(rotation, view.cam_from_world_t)
        rec.add_frame(frame)
        image.frame_id = image_id
        rec.add_image(image)
    for xyz, seen in zip(points, observations, strict=True):
        if len(seen) >= 2:
            track = pycolmap.Track()
            for image_id, n in seen:
                track.add_element(image_id, n)
            rec.add_point3D(xyz, track, np.array([128, 128, 128], np.uint8))
    return rec


def _layout(tmp_path: Path) -> tuple[Layout, RenderedScene, pycolmap.Reconstruction]:
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    scene = render_scene(layout.workspace.colmap_img_root, grid=(4, 3), size=(320, 240))
    rec = true_model(scene)
    write_model(rec, layout.workspace.georef_full)
    return layout, scene, rec


def _true_points(scene: RenderedScene, index: int) -> np.ndarray:
    """(H, W, 3) the surface point each pixel of view `index` sees."""
    view = scene.views[index]
    width, height = scene.size
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays = np.stack(
        [(u - width / 2) / scene.focal, (v - height / 2) / scene.focal, np.ones_like(u)]
    )
    directions = rays.reshape(3, -1).T @ view.cam_from_world_r
    centre = view.centre
    t = np.full(len(directions), np.inf)
    for a, b, c in PLANES:
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = (a * centre[0] + b * centre[1] + c - centre[2]) / (
                directions[:, 2] - a * directions[:, 0] - b * directions[:, 1]
            )
        ti[~(ti > 0)] = np.inf
        t = np.minimum(t, ti)
    return (centre + t[:, None] * directions).reshape(height, width, 3)


def test_the_cpu_cloud_is_dense_accurate_and_seen_by_the_right_images(tmp_path: Path) -> None:
    layout, scene, rec = _layout(tmp_path)
    ply, vis_path = run_densification(Context(PipelineOptions(), layout))
    cloud = read_ply(ply)
    visibility = read_vis(vis_path, expected_points=len(cloud.xyz))
    xyz = cloud.xyz.astype(np.float64)
    # dense: many times the sparse points, spread over the whole pit
    assert len(xyz) > 100 * rec.num_points3D()
    assert np.ptp(xyz[:, 0]) > 5 and np.ptp(xyz[:, 1]) > 4
    # accurate: on the true surface (cameras 6 m above it)
    error = np.abs(xyz[:, 2] - surface_z(xyz[:, :2]))
    assert np.median(error) < 0.01
    assert np.mean(error > 0.1) < 0.01
    # each point seen by its reference image and the consistent neighbours (2 at least),
    # indices ascending and valid, and in front of each of those cameras, in its image
    counts = visibility.counts
    assert counts.min() >= 1 + MvsSettings().min_consistent
    registered = sorted(rec.reg_image_ids())
    for n in np.random.default_rng(1).choice(len(xyz), 300, replace=False):
        seen = visibility.of(int(n))
        assert np.all(np.diff(seen.astype(np.int64)) > 0) and seen.max() < len(registered)
        for index in seen:
            image = rec.images[registered[int(index)]]
            cam = image.cam_from_world() * xyz[n]
            assert cam[2] > 0
            uv = image.camera.img_from_cam(cam)
            margin = MvsSettings().max_reproj_error  # the mean of the pixels fused
            assert -margin <= uv[0] < scene.size[0] + margin
            assert -margin <= uv[1] < scene.size[1] + margin
    # normals towards the cameras above, near the true ones (up on the floor)
    floor = (np.abs(xyz[:, 0]) < 2) & (np.abs(xyz[:, 1]) < 1.5)
    assert np.median(cloud.normals[floor, 2]) > 0.95
    assert cloud.colors is not None and cloud.colors.std() > 10  # the texture's colours


def test_sky_masked_pixels_give_no_point(tmp_path: Path) -> None:
    layout, scene, _ = _layout(tmp_path)
    workspace = layout.workspace
    for index, view in enumerate(scene.views):  # "sky" wherever the surface has x < 0
        keep = np.where(_true_points(scene, index)[..., 0] < 0, 0, 255).astype(np.uint8)
        workspace.mask_of(view.name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(workspace.mask_of(view.name)), keep)
    ply, _ = run_densification(Context(PipelineOptions(), layout))
    xyz = read_ply(ply).xyz
    assert len(xyz) > 10_000
    assert np.mean(xyz[:, 0] > 0.5) > 0.5
    assert xyz[:, 0].min() > -0.05  # none where every image is masked


def test_the_sparse_method_keeps_the_sparse_cloud(tmp_path: Path) -> None:
    layout, _, rec = _layout(tmp_path)
    options = PipelineOptions(dense_method=DenseMethod.SPARSE)
    ply, _ = run_densification(Context(options, layout))
    assert len(read_ply(ply).xyz) == rec.num_points3D()


def test_neighbours_share_points_and_are_not_the_image_itself(tmp_path: Path) -> None:
    _, _, rec = _layout(tmp_path)
    settings = MvsSettings(neighbours=3)
    views = make_views(rec, settings.max_image_size)
    neighbours = choose_neighbours(rec, views, settings)
    assert all(1 <= len(n) <= 3 and i not in n for i, n in enumerate(neighbours))
    # a grid of 4 x 3 views 1.3 m apart: the best neighbours are the adjacent ones
    centres = np.array([v.centre for v in views])
    for i, chosen in enumerate(neighbours):
        assert np.linalg.norm(centres[chosen[0]] - centres[i]) < 2.0


def test_a_smooth_map_is_exact_at_its_nodes_and_bilinear_between() -> None:
    from rdc.sfm.cpu_mvs import MAP_STEP

    def function(pixel: np.ndarray) -> np.ndarray:
        return np.column_stack([np.sin(pixel[:, 0] / 50), 3 * pixel[:, 1] - 2 * pixel[:, 0]])

    width, height = 101, 67
    mapped = smooth_map(function, width, height)
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    exact = function(np.column_stack([u.ravel(), v.ravel()])).reshape(height, width, 2)
    assert mapped.shape == (height, width, 2)
    nodes = exact[::MAP_STEP, ::MAP_STEP] - mapped[::MAP_STEP, ::MAP_STEP]
    assert np.abs(nodes).max() < 1e-4
    assert np.abs(mapped[..., 1] - exact[..., 1]).max() < 1e-2  # linear: exact but float32
    # between nodes, a curved function within the bilinear bound (step^2 / 8 * |f''|)
    assert np.abs(mapped[..., 0] - exact[..., 0]).max() < MAP_STEP**2 / 8 / 50**2 * 1.01


def test_the_median_of_depth_maps_is_numpys_nanmedian() -> None:
    rng = np.random.default_rng(3)
    for count in (2, 3, 4, 5):
        maps = [rng.uniform(1, 50, (40, 30)).astype(np.float32) for _ in range(count)]
        for depth in maps:
            depth[rng.random(depth.shape) < 0.45] = np.nan
        with np.errstate(all="ignore"), pytest.warns(RuntimeWarning, match="All-NaN"):
            expected = np.nanmedian(np.stack(maps), axis=0)
        median = median_of_maps(maps)
        assert median.dtype == np.float32
        np.testing.assert_allclose(median, expected, rtol=1e-6, equal_nan=True)
        assert np.isnan(median).any()  # some pixels have no depth in any map


def test_affine_is_the_matrix_product() -> None:
    rng = np.random.default_rng(4)
    points, matrix, offset = rng.normal(size=(100, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
    np.testing.assert_allclose(affine(points, matrix, offset), points @ matrix.T + offset)


def test_images_missing_or_no_model_stop_step_7(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    with pytest.raises(RdcError, match="no georef_full model"):
        run_densification(Context(PipelineOptions(), layout))
    rec = pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_frames_per_rig=4, num_points3D=50)
    )
    write_model(rec, layout.workspace.georef_full)
    with caplog.at_level(logging.INFO), pytest.raises(RdcError, match="cannot read the image"):
        run_densification(Context(PipelineOptions(), layout))
    assert "multi-view stereo on the CPU" in caplog.text
    ply = layout.workspace.georef_dense_ply
    assert not ply.exists() and not Path(f"{ply}.vis").exists()
    assert not (layout.workspace.dense / "cpu_mvs").exists()


def test_min_consistent_more_than_the_neighbours_is_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        full_parser().parse_args(["--dense_neighbours", "2", "--dense_min_consistent", "3"])
    assert (
        "--dense_min_consistent: must be <= --dense_neighbours (2), got 3"
        in capsys.readouterr().err
    )


def test_a_fusion_stride_fuses_fewer_points_as_accurate_over_the_same_ground(
    tmp_path: Path,
) -> None:
    clouds = {}
    for stride in (1, 2):
        layout, _, _ = _layout(tmp_path / str(stride))
        ply, vis_path = run_densification(
            Context(PipelineOptions(dense_fusion_stride=stride), layout)
        )
        cloud = read_ply(ply)
        assert len(read_vis(vis_path, expected_points=len(cloud.xyz)).counts) == len(cloud.xyz)
        clouds[stride] = cloud.xyz.astype(np.float64)
    every, strided = clouds[1], clouds[2]
    # fewer than half the points: one pixel in four starts a point, but more of the pixels
    # a point would have absorbed are left to start their own (0.43 here)
    assert 0.25 < len(strided) / len(every) < 0.5
    # as precise: the depth maps are the same
    for xyz in (every, strided):
        error = np.abs(xyz[:, 2] - surface_z(xyz[:, :2]))
        assert np.median(error) < 0.01 and np.mean(error > 0.1) < 0.01
    # over the same ground: every point of the full cloud has a strided one near it
    distance, _ = cKDTree(strided[:, :2]).query(every[:, :2])
    assert np.quantile(distance, 0.99) < 0.05


def test_the_clouds_settings_default_to_its_use() -> None:
    """With a lidar the cloud only places it: one pixel in 2 x 2 fused, 3 neighbours; as
    the ground truth (no lidar): every pixel, 4 neighbours. Images at 1000 pixels both."""
    from rdc.pipelines import NO_LIDAR_STEPS, PIPELINE_STEPS
    from rdc.sfm.densify import (
        FUSION_STRIDE_AS_GROUND_TRUTH,
        FUSION_STRIDE_WITH_LIDAR,
        MAX_IMAGE_SIZE,
        NEIGHBOURS_AS_GROUND_TRUTH,
        NEIGHBOURS_WITH_LIDAR,
        mvs_settings,
    )
    from rdc.step_options import DensificationStepOptions

    options = DensificationStepOptions.of(PipelineOptions())
    with_lidar, as_truth = mvs_settings(options), mvs_settings(options, ground_truth=True)
    assert (with_lidar.fusion_stride, with_lidar.max_image_size, with_lidar.neighbours) == (
        FUSION_STRIDE_WITH_LIDAR, MAX_IMAGE_SIZE, NEIGHBOURS_WITH_LIDAR,
    ) == (2, 1000, 3)  # fmt: skip
    assert (as_truth.fusion_stride, as_truth.max_image_size, as_truth.neighbours) == (
        FUSION_STRIDE_AS_GROUND_TRUTH, MAX_IMAGE_SIZE, NEIGHBOURS_AS_GROUND_TRUTH,
    ) == (1, 1000, 4)  # every pixel, the original's image size  # fmt: skip
    chosen = DensificationStepOptions.of(
        PipelineOptions(dense_fusion_stride=3, dense_max_image_size=640, dense_neighbours=5)
    )
    for ground_truth in (False, True):
        settings = mvs_settings(chosen, ground_truth=ground_truth)
        assert (settings.fusion_stride, settings.max_image_size, settings.neighbours) == (3, 640, 5)
    # each script's step 7 asks for its own defaults, under the same step and options
    (lidar_step,) = (s for s in PIPELINE_STEPS if s.number == 7)
    (without,) = (s for s in NO_LIDAR_STEPS if s.number == 7)
    assert lidar_step.resolve().__name__ == "run_densification"
    assert without.resolve().__name__ == "run_no_lidar_densification"
    assert without.key == lidar_step.key and without.options is lidar_step.options


def test_more_consistent_views_than_the_default_neighbours_is_refused() -> None:
    """--dense_min_consistent 4 with the lidar's 3 default neighbours: a clear error,
    not an empty cloud (the parser only sees --dense_neighbours when it is given)."""
    from rdc.errors import RdcError
    from rdc.sfm.densify import mvs_settings
    from rdc.step_options import DensificationStepOptions

    options = DensificationStepOptions.of(PipelineOptions(dense_min_consistent=4))
    with pytest.raises(RdcError, match="than the 3 each image is matched with"):
        mvs_settings(options)
    assert mvs_settings(options, ground_truth=True).min_consistent == 4  # 4 neighbours there


def test_depth_maps_made_side_by_side_give_the_cloud_of_one_after_the_other(
    tmp_path: Path,
) -> None:
    layout, _, rec = _layout(tmp_path)
    workspace = layout.workspace
    settings = MvsSettings(fusion_stride=2)
    root, masks = workspace.colmap_img_root, workspace.mask_of
    results = [
        dense_cloud(rec, root, masks, tmp_path / f"maps{n}", settings, threads=n) for n in (1, 3)
    ]
    (one, one_vis), (three, three_vis) = results
    assert len(one.xyz) > 10_000
    np.testing.assert_array_equal(one.xyz, three.xyz)
    np.testing.assert_array_equal(one.normals, three.normals)
    np.testing.assert_array_equal(one_vis.offsets, three_vis.offsets)
    np.testing.assert_array_equal(one_vis.image_indices, three_vis.image_indices)
