"""convert_dataset: the converted folder against the tiny scene's truth; bad input."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import av
import numpy as np
import pandas as pd
import pytest
import yaml
from dataset_scene import (
    HEIGHT,
    INTERPOLATED,
    N_FRAMES,
    NOT_REGISTERED,
    SKY_ROWS,
    STEM,
    WIDTH,
    TinyScene,
    cam_from_world,
    expected_pose,
    image_name,
    sources,
    true_depth,
)

from rdc.dataset.convert import (
    ConversionOptions,
    convert_into_dataset,
    convert_video,
    relative_dataset_folder,
    relative_poses,
)
from rdc.dataset.video_frames import block_min_depth, checked_block_min
from rdc.errors import RdcError
from rdc.formats.depth_maps import read_depth_map


def test_block_minimum_keeps_the_nearest_finite_depth() -> None:
    depth = np.array(
        [[1.0, np.inf, 4.0, 5.0, 9.0], [2.0, 3.0, np.inf, np.inf, 9.0], [7.0, 7.0, 7.0, 7.0, 9.0]],
        dtype=np.float32,
    )
    small = block_min_depth(depth, 2)  # cropped to 2 x 4, then 2 x 2 blocks
    np.testing.assert_array_equal(small, [[1.0, 4.0]])
    assert small.dtype == np.float32
    assert np.isinf(block_min_depth(np.full((2, 2), np.inf, np.float32), 2)).all()


def test_occlusion_check_empties_blocks_whose_nearest_surface_left_no_point() -> None:
    # a pole (depth 10) in front of the ground (depth 20) covering column 1; the lidar has
    # ground points in columns 0 and 3 only
    occlusion = np.full((4, 8), 20.0, np.float32)
    occlusion[:, 1] = 10.0
    depth = np.full((4, 8), np.inf, np.float32)
    depth[:, 0] = depth[:, 3] = 20.0
    depth[:, 6] = 20.0
    plain = block_min_depth(depth, 4)
    np.testing.assert_array_equal(plain, [[20.0, 20.0]])
    checked = checked_block_min(depth, occlusion, 4)
    assert np.isinf(checked[0, 0]) and checked[0, 1] == 20.0
    # a point on the pole keeps the block; the rim also catches a pole just outside it
    depth[2, 1] = 10.0
    assert checked_block_min(depth, occlusion, 4)[0, 0] == 10.0
    depth[2, 1] = np.inf
    occlusion[:, 1], occlusion[:, 4] = 20.0, 10.0
    assert np.isinf(checked_block_min(depth, occlusion, 4)[0, 0])
    assert checked_block_min(depth, occlusion, 4, rim_px=0)[0, 0] == 20.0
    # a slanted surface 2 % nearer within the block is not an occluder
    np.testing.assert_array_equal(
        checked_block_min(depth, np.full((4, 8), 19.6, np.float32), 4), [[20.0, 20.0]]
    )
    # no occluder at all (sky in the occlusion map): the depth stays
    sky = np.full((4, 8), np.inf, np.float32)
    np.testing.assert_array_equal(checked_block_min(depth, sky, 4), [[20.0, 20.0]])


def test_relative_poses_of_a_translation_are_scaled() -> None:
    poses = np.stack([np.eye(4)[:3], np.hstack([np.eye(3), [[-1.0], [0.0], [0.0]]])])
    relative = relative_poses(poses, 3.0)
    np.testing.assert_allclose(relative[0], np.eye(4)[:3])
    np.testing.assert_allclose(relative[1][:, 3], [3.0, 0.0, 0.0])  # centre of camera 2 at x=+1


def test_dataset_folder_mirrors_the_image_root() -> None:
    assert str(relative_dataset_folder([image_name(1), image_name(2)])) == "32x24/vid1"
    pictures = ["Individual_pictures/drone/grid/01.jpg", "Individual_pictures/drone/orbit/01.jpg"]
    assert str(relative_dataset_folder(pictures)) == "individual_pictures/drone"


def test_frames_depth_and_files(converted: TinyScene) -> None:
    folder = converted.video_dataset
    jpgs = sorted(p.name for p in folder.glob("*.jpg"))
    assert jpgs == [f"{STEM}_{f:05d}.jpg" for f in range(1, N_FRAMES + 1)]
    npys = sorted(int(p.stem[-5:]) for p in folder.glob("*.npy"))
    assert npys == [f for f in range(1, N_FRAMES + 1) if f not in (NOT_REGISTERED, INTERPOLATED)]
    for frame in npys:
        depth = np.load(folder / f"{STEM}_{frame:05d}.npy")
        assert depth.dtype == np.float32 and depth.shape == (HEIGHT // 2, WIDTH // 2)
        plane = 5.0 + 0.1 * frame
        assert np.isinf(depth[: SKY_ROWS // 2]).all()  # rows 0-3: no finite value
        np.testing.assert_allclose(depth[SKY_ROWS // 2], plane)  # rows 4-5: finite minimum
        assert depth[6, 6] == pytest.approx(3.0)  # the 3 m pixel at (12, 12) wins its block
        assert depth[5, 5] == pytest.approx(plane)  # the 0 (invalid) pixel is ignored
    import cv2

    image = cv2.imread(str(folder / f"{STEM}_00001.jpg"))
    assert image.shape == (HEIGHT // 2, WIDTH // 2, 3)

    k = np.loadtxt(folder / "intrinsics.txt")
    np.testing.assert_allclose(k, [[15.0, 0, 8.0], [0, 15.0, 6.0], [0, 0, 1]])
    camera = yaml.safe_load((folder / "camera.yaml").read_text())
    assert camera == {
        "model": "PINHOLE",
        "params": [15.0, 15.0, 8.0, 6.0],
        "width": WIDTH // 2,
        "height": HEIGHT // 2,
    }
    assert (folder / "interpolated.txt").read_text() == image_name(INTERPOLATED) + "\n"
    assert (folder / "not_registered.txt").read_text() == image_name(NOT_REGISTERED) + "\n"


def test_poses_are_metric_and_relative_to_the_first_frame(converted: TinyScene) -> None:
    poses = np.loadtxt(converted.video_dataset / "poses.txt")
    assert poses.shape == (N_FRAMES, 12)
    for frame in range(1, N_FRAMES + 1):
        row = poses[frame - 1]
        if frame == NOT_REGISTERED:
            assert np.isnan(row).all()
        else:
            np.testing.assert_allclose(row.reshape(3, 4), expected_pose(frame)[:3], atol=1e-9)
    metadata = pd.read_csv(converted.video_dataset / "metadata.csv")
    assert list(metadata.columns[:13]) == [
        "image_path", "frame", "time", "registered", "interpolated", "camera_id",
        "camera_model", "width", "height", "fx", "fy", "cx", "cy",
    ]  # fmt: skip
    assert list(metadata.columns[13:]) == [f"pose{r}{c}" for r in range(3) for c in range(4)]
    assert metadata["registered"].tolist() == [f != NOT_REGISTERED for f in range(1, 11)]
    # the original's columns: the input's time, the downscaled images' size and camera
    assert metadata["time"].tolist() == [round((f - 1) * 1e6 / 30) for f in range(1, 11)]
    assert set(metadata["width"]) == {WIDTH // 2} and set(metadata["height"]) == {HEIGHT // 2}
    assert metadata["camera_model"].nunique() == 1 and metadata["camera_id"].nunique() == 1
    assert metadata.loc[NOT_REGISTERED - 1, "width"] == WIDTH // 2  # one camera: known
    assert metadata["interpolated"].tolist() == [f == INTERPOLATED for f in range(1, 11)]
    np.testing.assert_allclose(metadata.iloc[:, 13:].to_numpy(), poses, equal_nan=True)
    np.testing.assert_allclose(metadata["fx"], 15.0)


def test_poses_read_by_evo_give_the_trajectory(converted: TinyScene) -> None:
    file_interface = pytest.importorskip(
        "evo.tools.file_interface", reason="missing evo: pip install '.[test]'"
    )
    trajectory = file_interface.read_kitti_poses_file(converted.video_dataset / "poses.txt")
    assert trajectory.num_poses == N_FRAMES
    for frame in range(1, N_FRAMES + 1):
        if frame == NOT_REGISTERED:
            assert np.isnan(trajectory.positions_xyz[frame - 1]).all()
            continue
        np.testing.assert_allclose(trajectory.poses_se3[frame - 1], expected_pose(frame), atol=1e-9)
    # Metric: consecutive frames are 2 x |(0.1, 0, 0.5)| apart.
    steps = np.linalg.norm(np.diff(trajectory.positions_xyz[:3], axis=0), axis=1)
    np.testing.assert_allclose(steps, 2 * np.hypot(0.1, 0.5), rtol=1e-9)


def test_visualization_video_decodes(converted: TinyScene) -> None:
    with av.open(str(converted.visualization)) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(frames) == N_FRAMES
    assert frames[0].shape == (HEIGHT, WIDTH, 3)  # 2 x 2 panels of 16 x 12
    border = frames[INTERPOLATED - 1][:2, 8:24].reshape(-1, 3).mean(axis=0)
    assert border[0] > 180 and 70 < border[1] < 190 and border[2] < 80  # orange
    assert frames[0][:2, 20:28].mean() < 40  # panel B over the sky: black


def test_parallel_conversion_gives_the_same_files(tiny_scene: TinyScene, tmp_path: Path) -> None:
    options = ConversionOptions(downscale=2, threads=2, video=False)
    result = convert_video(sources(tiny_scene), tmp_path / "out", tmp_path / "png", options)
    assert result.depth_maps == N_FRAMES - 2
    assert len(list((tmp_path / "png").glob("*.png"))) == N_FRAMES
    for frame in (1, 9):
        np.testing.assert_array_equal(
            np.load(tmp_path / "out" / f"{STEM}_{frame:05d}.npy"),
            np.minimum.reduceat(
                np.minimum.reduceat(_finite(true_depth(frame)), np.arange(0, HEIGHT, 2), axis=0),
                np.arange(0, WIDTH, 2),
                axis=1,
            ),
        )


def test_occlusion_maps_empty_blocks_a_nearer_occluder_covers(
    tiny_scene: TinyScene, tmp_path: Path
) -> None:
    # a thin object at 2 m in frame 1's occlusion map, left of the 3 m pixel: no lidar point
    occlusion_dir = tmp_path / "occlusion"
    shutil.copytree(tiny_scene.occlusion_dir, occlusion_dir)
    name = f"{STEM}_00001.jpg.gz"
    occlusion = read_depth_map(occlusion_dir / name, WIDTH, HEIGHT)
    occlusion[8:16, 20] = 2.0
    with gzip.open(occlusion_dir / name, "wb") as f:
        f.write(occlusion.astype(np.float32).tobytes())
    checked, plain = tmp_path / "checked", tmp_path / "plain"
    changed = sources(tiny_scene, occlusion_dir=occlusion_dir)
    convert_video(changed, checked, None, ConversionOptions(downscale=2))
    convert_video(changed, plain, None, ConversionOptions(downscale=2, occlusion_check=False))
    depth, before = (np.load(d / f"{STEM}_00001.npy") for d in (checked, plain))
    # blocks of columns 20-21 (rows 8-15) hold it; a one-pixel rim reaches columns 18-19
    # and rows 6-7, 16-17
    assert np.isinf(depth[3:9, 9:11]).all() and np.isfinite(before[3:9, 9:11]).all()
    untouched = np.ones(depth.shape, bool)
    untouched[3:9, 9:11] = False
    np.testing.assert_array_equal(depth[untouched], before[untouched])


def _finite(depth: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(depth) & (depth > 0), depth, np.inf).astype(np.float32)


def _nothing_left(parent: Path) -> None:
    leftovers = [p for p in parent.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert leftovers == []


def test_missing_depth_folder(tiny_scene: TinyScene) -> None:
    missing = tiny_scene.root / "no_depth"
    with pytest.raises(RdcError) as caught:
        convert_into_dataset(sources(tiny_scene, depth_dir=missing), tiny_scene.dataset_root)
    assert caught.value.path == missing and caught.value.fix
    assert not tiny_scene.dataset_root.exists()


def test_metadata_without_image_path(tiny_scene: TinyScene, tmp_path: Path) -> None:
    bad = tmp_path / "bad_metadata.csv"
    pd.read_csv(tiny_scene.metadata).rename(columns={"image_path": "name"}).to_csv(bad)
    with pytest.raises(RdcError) as caught:
        convert_into_dataset(sources(tiny_scene, metadata_path=bad), tiny_scene.dataset_root)
    assert caught.value.path == bad and "image_path" in str(caught.value) and caught.value.fix
    assert not tiny_scene.dataset_root.exists()


@pytest.mark.parametrize("threads", [1, 2])
def test_depth_of_the_wrong_size(tiny_scene: TinyScene, threads: int) -> None:
    wrong = tiny_scene.depth_dir / f"{STEM}_00009.jpg.gz"
    with gzip.open(wrong, "wb") as f:
        f.write(np.ones((HEIGHT // 2, WIDTH // 2), np.float32).tobytes())
    visualization_root = tiny_scene.layout.converted.visualization
    with pytest.raises(RdcError) as caught:
        convert_into_dataset(
            sources(tiny_scene),
            tiny_scene.dataset_root,
            visualization_root,
            ConversionOptions(downscale=2, threads=threads),
        )
    assert caught.value.path == wrong
    assert "32x24" in str(caught.value) and caught.value.fix
    assert not tiny_scene.video_dataset.exists() and not tiny_scene.visualization.exists()
    _nothing_left(tiny_scene.layout.converted.root)


def test_cameras_that_differ_get_files_per_frame(tiny_scene: TinyScene, tmp_path: Path) -> None:
    import pycolmap

    model = pycolmap.Reconstruction()
    model.add_camera_with_trivial_rig(
        pycolmap.Camera.create_from_model_name(1, "PINHOLE", 30.0, WIDTH, HEIGHT)
    )
    zoomed = pycolmap.Camera.create_from_model_name(2, "OPENCV", 40.0, WIDTH, HEIGHT)
    zoomed.params = [40.0, 41.0, 16.0, 12.0, 0.01, -0.02, 0.001, 0.002]
    model.add_camera_with_trivial_rig(zoomed)
    for frame in range(1, N_FRAMES + 1):
        if frame != NOT_REGISTERED:
            camera_id = 2 if frame in (7, 8) else 1
            image = pycolmap.Image(name=image_name(frame), camera_id=camera_id, image_id=frame)
            model.add_image_with_trivial_frame(image, pycolmap.Rigid3d(cam_from_world(frame)[:3]))
    changed = tmp_path / "model"
    changed.mkdir()
    model.write_text(str(changed))
    out = tmp_path / "out"
    convert_video(
        sources(tiny_scene, final_model=changed), out, None, ConversionOptions(downscale=2)
    )
    assert not (out / "intrinsics.txt").exists() and not (out / "camera.yaml").exists()
    k = np.loadtxt(out / f"{STEM}_00007_intrinsics.txt")
    np.testing.assert_allclose(k, [[20.0, 0, 8.0], [0, 20.5, 6.0], [0, 0, 1]])
    camera = yaml.safe_load((out / f"{STEM}_00007_camera.yaml").read_text())
    assert camera["model"] == "OPENCV" and camera["width"] == WIDTH // 2
    np.testing.assert_allclose(camera["params"], [20.0, 20.5, 8.0, 6.0, 0.01, -0.02, 0.001, 0.002])
    assert (out / f"{STEM}_00001_camera.yaml").is_file()
    assert not (out / f"{STEM}_{NOT_REGISTERED:05d}_camera.yaml").exists()
    metadata = pd.read_csv(out / "metadata.csv")
    assert np.isnan(metadata.loc[NOT_REGISTERED - 1, "fx"])  # several cameras: unknown
