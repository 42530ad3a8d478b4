"""add_video_to_model.py on the tiny synthetic scene: steps 2 and 3 give the database and the
videos' metadata, the input model holds the pictures and some frames of the first video at
their true poses."""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.cli import add_video_to_model as add_cli
from rdc.formats.centroid import write_centroid
from rdc.formats.colmap_model import images_by_name
from rdc.formats.database import existing_images
from rdc.frames import (
    cam_from_world_from_ned_quat,
    camera_centre,
    ned_quat_from_cam_from_world,
    rotation_angle_deg,
)
from rdc.layout import Layout
from rdc.media.step import run_pictures, run_videos
from rdc.options import PipelineOptions
from rdc.pipelines import step_context
from rdc.synthetic.truth import SceneTruth, load_truth

QUATERNIONS = ["frame_quat_w", "frame_quat_x", "frame_quat_y", "frame_quat_z"]


@dataclass
class Scene:
    truth: SceneTruth
    layout: Layout
    thorough: Path
    """The input model: the pictures and every fifth frame of flight_01, true poses."""
    centroid: Path

    @property
    def database(self) -> Path:
        return self.layout.workspace.thorough_db

    def metadata(self, stem: str) -> Path:
        return self.layout.workspace.video_folder("320x240", stem).metadata

    def true_poses(self, stem: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Image name -> true (cam_from_world R, camera centre) of a video's frames."""
        video = self.truth.video(stem)
        table = pd.read_csv(self.metadata(stem))
        index = {frame: i for i, frame in enumerate(video.frames)}
        poses = {}
        for name, frame in zip(table["image_path"], table["frame"], strict=True):
            i = index[int(frame)]
            rotation = video.cam_from_world_r[i]
            poses[name] = (rotation, camera_centre(rotation, video.cam_from_world_t[i]))
        return poses


def _true_model(scene_truth: SceneTruth, layout: Layout, folder: Path, *, frames: bool) -> None:
    """The pictures (and, with `frames`, every fifth frame of flight_01) at their true poses,
    with the database's ids and cameras, and one 3D point seen by two pictures."""
    database = layout.workspace.thorough_db
    ids = existing_images(database)
    with pycolmap.Database.open(str(database)) as db:
        cameras = {int(c.camera_id): c for c in db.read_all_cameras()}
    rec = pycolmap.Reconstruction()
    posed: list[tuple[str, np.ndarray, np.ndarray]] = []
    names, rotations, translations = scene_truth.pictures()
    posed += [
        (f"Individual_pictures/{n}", r, t)
        for n, r, t in zip(names, rotations, translations, strict=True)
    ]
    if frames:
        video = scene_truth.video("flight_01")
        for i in range(0, len(video.frames), 5):
            name = f"Videos/320x240/flight_01/flight_01_{video.frames[i]:05d}.jpg"
            posed.append((name, video.cam_from_world_r[i], video.cam_from_world_t[i]))
    for k, (name, rotation, translation) in enumerate(posed):
        image_id, camera_id = ids[name]
        if not rec.exists_camera(camera_id):
            rec.add_camera_with_trivial_rig(cameras[camera_id])
        keypoints = np.array([[10.0, 20.0]]) if k < 2 else np.zeros((0, 2))
        image = pycolmap.Image(
            name=name, keypoints=keypoints, camera_id=camera_id, image_id=image_id
        )
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rotation), translation)
        rec.add_image_with_trivial_frame(image, pose)
    first, second = (ids[posed[k][0]][0] for k in (0, 1))
    rec.add_point3D(
        np.zeros(3),
        pycolmap.Track([pycolmap.TrackElement(first, 0), pycolmap.TrackElement(second, 0)]),
    )
    folder.mkdir(parents=True)
    rec.write_binary(folder)


@pytest.fixture(scope="module")
def scene(tiny_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Scene:
    root = tmp_path_factory.mktemp("tiny_add_video")
    layout = Layout.from_folders(tiny_scene / "Input", root / "W", root / "R", root / "C")
    truth = load_truth(tiny_scene / "truth")
    centroid = write_centroid(layout.workspace.lidar / "scan_01_centroid.txt", truth.centroid)
    options = PipelineOptions(system=truth.scene["system"], total_frames=20)
    run_pictures(step_context("pictures", options, layout))
    run_videos(step_context("videos", options, layout))
    thorough = root / "thorough"
    _true_model(truth, layout, thorough, frames=True)
    return Scene(truth, layout, thorough, centroid)


def _argv(scene: Scene, stem: str, out: Path, *extra: str | Path) -> list[str]:
    return [
        "--metadata", str(scene.metadata(stem)), "--database", str(scene.database),
        "--input_model", str(scene.thorough), "--output_model", str(out), *map(str, extra),
    ]  # fmt: skip


def _pose(image: pycolmap.Image) -> tuple[np.ndarray, np.ndarray]:
    """(cam_from_world R, camera centre)."""
    return image.cam_from_world().rotation.matrix(), np.asarray(image.projection_center())


def test_the_frames_get_their_telemetry_poses_and_database_ids(
    scene: Scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table = pd.read_csv(scene.metadata("flight_02"))
    listed = list(table["image_path"][::2])
    video_list = tmp_path / "frames.txt"
    video_list.write_text("".join(f"{name}\n" for name in listed))
    out = tmp_path / "out"
    argv = _argv(scene, "flight_02", out, "--video_list", video_list, "--output_format", "txt")
    assert add_cli.main(argv) == 0
    assert f"{len(listed)} frames added (camera 3, 0 replacing" in capsys.readouterr().out
    assert (out / "images.txt").is_file()
    given = pycolmap.Reconstruction(scene.thorough)
    rec = pycolmap.Reconstruction(out)
    assert rec.num_points3D() == 0 and given.num_points3D() == 1
    assert rec.num_images() == given.num_images() + len(listed)
    for image_id, image in given.images.items():  # the model's own images, unchanged
        assert rec.images[image_id].name == image.name
        np.testing.assert_allclose(
            rec.images[image_id].cam_from_world().matrix(), image.cam_from_world().matrix()
        )
    database = existing_images(scene.database)
    by_name = images_by_name(rec)
    rows = table.set_index("image_path")
    truth = scene.true_poses("flight_02")
    centre_errors, angles = [], []
    for name in listed:
        image = rec.images[by_name[name]]
        assert (image.image_id, image.camera_id) == database[name]
        rotation, centre = _pose(image)
        row = rows.loc[name]
        np.testing.assert_allclose(centre, row[["x", "y", "z"]].to_numpy(float), atol=1e-6)
        telemetry = cam_from_world_from_ned_quat(row[QUATERNIONS].to_numpy(float))
        np.testing.assert_allclose(rotation, telemetry, atol=1e-9)
        true_rotation, true_centre = truth[name]
        centre_errors.append(np.linalg.norm(centre - true_centre))
        angles.append(rotation_angle_deg(true_rotation, rotation))
    noise = scene.truth.scene.get("gps_noise_m", 1.0)
    assert np.median(centre_errors) < 4 * noise + 1 and max(centre_errors) < 10 * noise + 2
    assert np.median(angles) < 3.0 and max(angles) < 6.0


def test_exact_telemetry_gives_the_true_poses(scene: Scene, tmp_path: Path) -> None:
    """Telemetry written from the truth (in system coordinates, as a drone's) comes back as
    the truth: the pose conventions of the metadata, the model and the truth agree."""
    table = pd.read_csv(scene.metadata("flight_02"))
    truth = scene.true_poses("flight_02")
    rotations = np.array([truth[n][0] for n in table["image_path"]])
    centres = np.array([truth[n][1] for n in table["image_path"]])
    table[["x", "y", "z"]] = centres + scene.truth.centroid
    table[QUATERNIONS] = ned_quat_from_cam_from_world(rotations)
    exact = tmp_path / "metadata.csv"
    table.to_csv(exact, index=False, float_format="%.12f")
    out = tmp_path / "out"
    argv = _argv(scene, "flight_02", out, "--centroid_path", scene.centroid)
    argv[argv.index("--metadata") + 1] = str(exact)
    assert add_cli.main(argv) == 0
    rec = pycolmap.Reconstruction(out)
    by_name = images_by_name(rec)
    assert set(truth) <= set(by_name)  # without a list: every frame of the metadata
    for name, (true_rotation, true_centre) in truth.items():
        rotation, centre = _pose(rec.images[by_name[name]])
        np.testing.assert_allclose(centre, true_centre, atol=1e-6)
        assert rotation_angle_deg(true_rotation, rotation) < 1e-5


def test_frames_the_model_holds_get_the_telemetry_pose(
    scene: Scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert add_cli.main(_argv(scene, "flight_01", out, "-q")) == 0
    frames = len(pd.read_csv(scene.metadata("flight_01")))
    in_model = len(range(0, frames, 5))
    assert f"{frames} frames added (camera 3, {in_model} replacing" in capsys.readouterr().out
    given = pycolmap.Reconstruction(scene.thorough)
    rec = pycolmap.Reconstruction(out)
    assert rec.num_images() == given.num_images() - in_model + frames
    rows = pd.read_csv(scene.metadata("flight_01")).set_index("image_path")
    name = "Videos/320x240/flight_01/flight_01_00006.jpg"  # in the model at its true pose
    image = rec.images[images_by_name(rec)[name]]
    assert image.image_id == images_by_name(given)[name]
    np.testing.assert_allclose(
        _pose(image)[1], rows.loc[name, ["x", "y", "z"]].to_numpy(float), atol=1e-6
    )


def _database_copy(scene: Scene, tmp_path: Path, statement: str, *values: object) -> Path:
    copy = tmp_path / "copy.db"
    copy.write_bytes(scene.database.read_bytes())
    with sqlite3.connect(copy) as db:
        db.execute(statement, values)
    return copy


def test_frames_absent_from_the_database_or_the_metadata_are_named(
    scene: Scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    gone = "Videos/320x240/flight_02/flight_02_00004.jpg"
    copy = _database_copy(scene, tmp_path, "DELETE FROM images WHERE name = ?", gone)
    argv = _argv(scene, "flight_02", out)
    argv[argv.index("--database") + 1] = str(copy)
    assert add_cli.main(argv) == EXIT_USER_ERROR
    assert f"copy.db: 1 frame(s) are not in the database: {gone}" in capsys.readouterr().err
    video_list = tmp_path / "frames.txt"
    video_list.write_text("Videos/320x240/flight_01/flight_01_00001.jpg\n")
    assert add_cli.main([*_argv(scene, "flight_02", out), "--video_list", str(video_list)]) == 2
    err = capsys.readouterr().err
    assert "frames.txt: 1 listed frame(s) are not in the metadata: Videos/320x240/flight_01" in err
    assert not out.exists()


def test_the_camera_is_asked_for_when_ambiguous_or_absent(
    scene: Scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    odd = "Videos/320x240/flight_02/flight_02_00007.jpg"
    copy = _database_copy(scene, tmp_path, "UPDATE images SET camera_id = 1 WHERE name = ?", odd)
    argv = _argv(scene, "flight_02", out)
    argv[argv.index("--database") + 1] = str(copy)
    assert add_cli.main(argv) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert "copy.db: the frames have 2 cameras in the database (1, 3)" in err
    assert "give --camera_id, one of the model's cameras: 1 (" in err
    assert add_cli.main([*argv, "--camera_id", "3"]) == 0
    rec = pycolmap.Reconstruction(out)
    assert rec.images[images_by_name(rec)[odd]].camera_id == 3
    assert add_cli.main([*argv, "--camera_id", "7"]) == EXIT_USER_ERROR
    assert "--camera_id 7 is not a camera of the model" in capsys.readouterr().err
    # A model without the video's camera (only the pictures): it must be given.
    pictures = tmp_path / "pictures"
    _true_model(scene.truth, scene.layout, pictures, frames=False)
    argv = _argv(scene, "flight_02", tmp_path / "out2")
    argv[argv.index("--input_model") + 1] = str(pictures)
    assert add_cli.main(argv) == EXIT_USER_ERROR
    assert "the database's camera of these frames, 3, is not in the model" in (
        capsys.readouterr().err
    )
    assert add_cli.main([*argv, "--camera_id", "1"]) == 0


def test_positions_outside_the_models_frame_and_outputs_inside_the_input_are_refused(
    scene: Scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = _argv(scene, "flight_02", out, "--centroid_path", scene.centroid)
    assert add_cli.main(argv) == EXIT_USER_ERROR  # step 3's metadata is centred already
    assert "they were centred already" in capsys.readouterr().err
    table = pd.read_csv(scene.metadata("flight_02"))
    table[["x", "y", "z"]] += scene.truth.centroid
    system = tmp_path / "metadata.csv"
    table.to_csv(system, index=False)
    argv = _argv(scene, "flight_02", out)
    argv[argv.index("--metadata") + 1] = str(system)
    assert add_cli.main(argv) == EXIT_USER_ERROR
    assert "metadata.csv: the positions lie up to" in capsys.readouterr().err
    assert not out.exists()
    inside = _argv(scene, "flight_02", scene.thorough / "out")
    assert add_cli.main(inside) == EXIT_USER_ERROR
    assert "is inside the input folder" in capsys.readouterr().err
    assert add_cli.main([*_argv(scene, "flight_02", out), "--system", "epsg:4326"]) == 2
    assert "not a projected CRS" in capsys.readouterr().err
    assert not (scene.thorough / "out").exists() and not out.exists()
