"""`convert_euroc.py` on EuRoC sequences written from a synthetic scene (`rdc.synthetic.euroc`):
the ground-truth model is the scene's truth, the videos and metadata are the pipeline's
input, the cloud is the lidar; bad sequences are refused with clear messages."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rdc.cli.convert_euroc import main
from rdc.errors import RdcError
from rdc.formats.cloud_io import read_las, read_ply
from rdc.formats.colmap_model import read_model
from rdc.formats.euroc import GroundTruth, read_camera_csv, read_camera_yaml, read_ground_truth
from rdc.frames import cam_from_world_from_ned_quat, camera_centre, rotation_angle_deg
from rdc.media.euroc import interpolate_poses
from rdc.media.metadata import read_metadata_csv
from rdc.media.probe import probe_video
from rdc.media.telemetry.sources import read_calibration
from rdc.synthetic.euroc import (
    CAMERA_T_BS,
    GROUND_TRUTH_RATE,
    TRUTH_T_BS,
    WORLD_FROM_CLOUD,
    EurocSequence,
    write_euroc,
)
from rdc.synthetic.generate import generate
from rdc.synthetic.presets import Preset
from rdc.synthetic.truth import load_truth
from tests.synthetic.synthetic_support import micro_preset

FRAMES = 15  # half a second at 30 fps


def _micro() -> Preset:
    return micro_preset("micro-euroc")


@dataclass(frozen=True)
class Converted:
    scene: Path
    root: Path
    out: Path
    sequences: list[EurocSequence]


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> Converted:
    """A micro scene (two 96 x 72 videos of 15 frames, 5000 lidar points: a few seconds),
    written as EuRoC sequences and converted."""
    base = tmp_path_factory.mktemp("euroc")
    scene = generate(base / "scene", _micro(), 0, workers=1)
    sequences = write_euroc(scene, base / "euroc")
    assert main(["--root", str(base / "euroc"), "--output_dir", str(base / "out"), "-q"]) == 0
    return Converted(scene, base / "euroc", base / "out", sequences)


def _copy(converted: Converted, tmp_path: Path, sequence: str = "V1_01_synthetic") -> Path:
    """One sequence of the EuRoC folder, copied to alter it."""
    root = tmp_path / "euroc"
    shutil.copytree(converted.root / sequence, root / sequence)
    return root


def test_the_euroc_folder_is_as_euroc_writes_it(converted: Converted) -> None:
    mav = converted.root / "V1_01_synthetic" / "mav0"
    assert (mav / "cam0" / "data.csv").read_text().startswith("#timestamp [ns],filename\n")
    header = (mav / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()[0]
    assert header.startswith("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w []")
    camera = read_camera_yaml(mav / "cam0" / "sensor.yaml")
    assert camera.distortion_model == "radial-tangential" and camera.rate_hz == 30.0
    truth = read_ground_truth(mav / "state_groundtruth_estimate0" / "data.csv")
    assert len(truth.timestamps_ns) == (FRAMES - 1) * GROUND_TRUTH_RATE + 1  # 4x the frames'
    for transform in (CAMERA_T_BS, TRUTH_T_BS, WORLD_FROM_CLOUD):
        assert not np.allclose(transform, np.eye(4), atol=1e-3)
    assert len(list((mav / "cam0" / "data").glob("*.png"))) == FRAMES
    assert (mav / "pointcloud0" / "data.ply").is_file()


def test_the_ground_truth_model_is_the_scenes_truth(converted: Converted) -> None:
    truth = load_truth(converted.scene / "truth")
    model = read_model(converted.out / "V1" / "colmap_from_GT")
    assert model.num_images() == 2 * FRAMES and model.num_cameras() == 2
    by_name = {image.name: image for image in model.images.values()}
    for sequence in converted.sequences:
        video = truth.video(sequence.video)
        names = sorted(n for n in by_name if n.startswith(f"{sequence.name}/mav0/cam0/data/"))
        assert len(names) == FRAMES
        for i, name in enumerate(names):
            pose = by_name[name].cam_from_world()
            rotation = pose.rotation.matrix()
            np.testing.assert_allclose(rotation, video.cam_from_world_r[i], atol=1e-9)
            np.testing.assert_allclose(
                camera_centre(rotation, pose.translation),
                camera_centre(video.cam_from_world_r[i], video.cam_from_world_t[i]),
                atol=1e-9,
            )
        camera = model.cameras[by_name[names[0]].camera_id]
        fx, fy, cx, cy = video.camera.params
        assert camera.model.name == "OPENCV"
        np.testing.assert_allclose(camera.params, [fx, fy, cx, cy, 0, 0, 0, 0], atol=1e-12)


def test_the_videos_and_their_metadata_are_the_pipelines_input(converted: Converted) -> None:
    truth = load_truth(converted.scene / "truth")
    videos = converted.out / "V1" / "Videos"
    assert (converted.out / "V1" / "Pictures").is_dir()
    for sequence in converted.sequences:
        video = probe_video(videos / f"{sequence.converted_stem}.mp4")
        assert video.n_frames == FRAMES and video.fps == pytest.approx(30.0)
        assert (video.width, video.height) == (96, 72)
        table = read_metadata_csv(videos / f"{sequence.converted_stem}_metadata.csv", video)
        assert table["location_valid"].all() and table["indoor"].all()
        assert set(table["camera_model"]) == {"OPENCV"}
        true = truth.video(sequence.video)
        calibration = videos / f"{sequence.converted_stem}_calibration.txt"
        model, params = read_calibration(calibration, 96, 72)  # held by step 4
        assert model == "OPENCV" and params == (*true.camera.params, 0.0, 0.0, 0.0, 0.0)
        assert table["camera_params"][0] == params
        centres = camera_centre(true.cam_from_world_r, true.cam_from_world_t)
        np.testing.assert_allclose(table[["x", "y", "z"]].to_numpy(), centres, atol=1e-7)
        quaternions = table[["frame_quat_w", "frame_quat_x", "frame_quat_y", "frame_quat_z"]]
        rotations = cam_from_world_from_ned_quat(quaternions.to_numpy())
        assert rotation_angle_deg(rotations, true.cam_from_world_r).max() < 1e-6
        step = np.diff(table["time"].to_numpy())
        assert np.all(np.abs(step - 1e6 / 30) <= 1)  # microseconds


def test_the_cloud_is_the_lidar_in_the_world(converted: Converted) -> None:
    truth = load_truth(converted.scene / "truth")
    las = read_las(converted.scene / "Input" / truth.scene["lidar"][0]["path"]).to_cloud()
    cloud = read_ply(converted.out / "V1" / "Lidar" / "data.ply")
    expected = las.xyz - truth.centroid
    assert len(cloud) == len(las)
    assert np.abs(cloud.xyz.astype(np.float64) - expected).max() < 1e-4  # float32
    np.testing.assert_array_equal(cloud.intensity, las.intensity)
    raw = read_ply(converted.root / "V1_01_synthetic" / "mav0" / "pointcloud0" / "data.ply")
    assert np.abs(raw.xyz.astype(np.float64) - expected).max() > 1.0  # the scanner's frame


def test_binary_model_with_the_clouds_points_and_ffmpeg(
    converted: Converted, tmp_path: Path
) -> None:
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("no ffmpeg executable on the PATH")
    root = _copy(converted, tmp_path)
    args = ["--root", str(root), "--output_dir", str(tmp_path / "out"), "-q"]
    assert (
        main([*args, "--colmap_format", ".bin", "--pointcloud_to_colmap", "--ffmpeg", ffmpeg]) == 0
    )
    model_folder = tmp_path / "out" / "V1" / "colmap_from_GT"
    assert (model_folder / "images.bin").is_file()
    model = read_model(model_folder)
    assert model.num_points3D() == len(read_ply(tmp_path / "out" / "V1" / "Lidar" / "data.ply"))
    video = probe_video(tmp_path / "out" / "V1" / "Videos" / "V1_01_synthetic_cam0.mp4")
    assert video.n_frames == FRAMES and video.fps == pytest.approx(30.0)
    assert not (tmp_path / "out" / "V2").exists()  # no V2 sequence


def _run(root: Path, out: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    status = main(["--root", str(root), "--output_dir", str(out), "-q"])
    return status, capsys.readouterr().err


def test_a_missing_sensor_yaml_is_named(
    converted: Converted, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = _copy(converted, tmp_path)
    missing = root / "V1_01_synthetic" / "mav0" / "cam0" / "sensor.yaml"
    missing.unlink()
    status, err = _run(root, tmp_path / "out", capsys)
    assert status == 2
    assert f"{missing}: no sensor.yaml" in err and "Fix:" in err


def test_another_distortion_model_is_refused(
    converted: Converted, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = _copy(converted, tmp_path)
    path = root / "V1_01_synthetic" / "mav0" / "cam0" / "sensor.yaml"
    path.write_text(path.read_text().replace("radial-tangential", "equidistant"))
    status, err = _run(root, tmp_path / "out", capsys)
    assert status == 2
    assert str(path) in err and "'equidistant'" in err and "radial-tangential" in err


def test_frames_outside_the_ground_truth_are_left_out_or_refused(
    converted: Converted, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = _copy(converted, tmp_path)
    csv = root / "V1_01_synthetic" / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    header, *rows = csv.read_text().splitlines(keepends=True)
    csv.write_text(header + "".join(rows[GROUND_TRUTH_RATE + 1 :]))  # frames 1 and 2 are out
    status, err = _run(root, tmp_path / "out", capsys)
    assert status == 0
    assert "2 of 15 frames are outside the ground truth's time span" in err
    videos = tmp_path / "out" / "V1" / "Videos"
    video = probe_video(videos / "V1_01_synthetic_cam0.mp4")
    assert video.n_frames == FRAMES - 2
    assert len(read_metadata_csv(videos / "V1_01_synthetic_cam0_metadata.csv", video)) == 13

    late = [f"{int(r.split(',', 1)[0]) + 10**10},{r.split(',', 1)[1]}" for r in rows]
    csv.write_text(header + "".join(late))  # 10 s after the last frame
    status, err = _run(root, tmp_path / "out2", capsys)
    assert status == 2
    assert "none of its 15 frames" in err and "ground truth's time span" in err


def test_a_folder_without_sequences_and_an_output_inside_the_input_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, err = _run(tmp_path, tmp_path.parent / f"{tmp_path.name}_out", capsys)
    assert status == 2 and "no EuRoC sequence here" in err
    status = main(["--root", str(tmp_path), "--output_dir", str(tmp_path / "out")])
    assert status == 2 and "inside the input folder" in capsys.readouterr().err


def test_poses_between_ground_truth_rows_are_interpolated() -> None:
    quarter = Rotation.from_euler("z", 90, degrees=True).as_quat(scalar_first=True)
    truth = GroundTruth(
        timestamps_ns=np.array([10**18, 10**18 + 10**9], dtype=np.int64),
        positions=np.array([[0.0, 0.0, 0.0], [2.0, -4.0, 1.0]]),
        quaternions_wxyz=np.array([[1.0, 0.0, 0.0, 0.0], quarter]),
    )
    times = np.array([10**18, 10**18 + 250_000_000, 10**18 + 10**9], dtype=np.int64)
    rotation, position = interpolate_poses(truth, times)
    np.testing.assert_allclose(position, [[0, 0, 0], [0.5, -1.0, 0.25], [2, -4, 1]], atol=1e-12)
    angles = Rotation.from_matrix(rotation).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(angles[:, 2], [0.0, 22.5, 90.0], atol=1e-9)
    np.testing.assert_allclose(angles[:, :2], 0.0, atol=1e-9)


CAMERA_YAML = """%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3, 0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def test_the_sensor_files_are_read_and_their_faults_named(tmp_path: Path) -> None:
    path = tmp_path / "sensor.yaml"
    path.write_text(CAMERA_YAML)
    camera = read_camera_yaml(path)
    assert (camera.width, camera.height, camera.rate_hz) == (752, 480, 20.0)
    assert camera.intrinsics == (458.654, 457.296, 367.215, 248.375)
    np.testing.assert_array_equal(camera.body_from_camera[:3, 3], [0.1, 0.2, 0.3])
    for old, new, message in [
        ("T_BS:", "T_XX:", "no 'T_BS' field"),
        ("1.0, 0.0, 0.0, 0.1", "2.0, 0.0, 0.0, 0.1", "not a rigid transform"),
        ("[752, 480]", "[752]", "'resolution' has 1 values, expected 2"),
    ]:
        path.write_text(CAMERA_YAML.replace(old, new))
        with pytest.raises(RdcError, match=message) as error:
            read_camera_yaml(path)
        assert error.value.path == path
    csv = tmp_path / "data.csv"
    csv.write_text("#timestamp [ns],filename\n200,b.png\n100,a.png\n")
    frames = read_camera_csv(csv)
    assert list(frames.timestamps_ns) == [100, 200] and frames.filenames == ("a.png", "b.png")
    csv.write_text("#timestamp [ns],filename\n100,a.png\n100,b.png\n")
    with pytest.raises(RdcError, match="line 3: the timestamp 100 is on an earlier line too"):
        read_camera_csv(csv)
    truth = tmp_path / "truth.csv"
    truth.write_text("#timestamp, p_RS_R_x [m], p_RS_R_y [m], q_RS_w []\n1,0,0,1\n")
    with pytest.raises(RdcError, match="no column 'p_RS_R_z \\[m\\]'"):
        read_ground_truth(truth)
