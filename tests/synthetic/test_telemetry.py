"""The synthetic scenes' real telemetry (`--telemetry`): Parrot and GoPro MP4s and DJI SRT files
read back through `rdc.media.telemetry.sources` to the values written, within their quantization."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rdc.errors import RdcError
from rdc.media.probe import probe_video
from rdc.media.telemetry.sources import read_telemetry
from rdc.synthetic.cameras import SyntheticCamera
from rdc.synthetic.generate import _already_there, _telemetry_kinds
from rdc.synthetic.presets import get_preset
from rdc.synthetic.telemetry import (
    SrtFocal,
    focal_35mm,
    frame_times_s,
    srt_one_hz,
    srt_per_frame,
    write_gopro_track,
    write_parrot_track,
)
from tests.media.helpers import write_video
from tests.synthetic.synthetic_support import run_module

SYSTEM = "EPSG:2154"
CAMERA = SyntheticCamera("PINHOLE", 64, 48, (55.0, 55.0, 32.0, 24.0))
ORIGIN = np.array([650_120.0, 6_860_340.0, 30.0])


def _flight(n: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Straight, steady motion (so that 1 Hz samples interpolate exactly): system positions
    and body -> NED quaternions turning at a constant rate."""
    t = np.arange(n) / fps
    xyz = ORIGIN + np.column_stack([3.0 * t, -1.5 * t, 20.0 + 0.5 * t])
    rotation = Rotation.from_euler("ZYX", np.column_stack([10 + 8 * t, -35 + 0 * t, 0 * t]), True)
    return xyz, rotation.as_quat(canonical=True, scalar_first=True)


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    r1 = Rotation.from_quat(q1, scalar_first=True)
    r2 = Rotation.from_quat(q2, scalar_first=True)
    return np.degrees((r1.inv() * r2).magnitude())


def test_a_parrot_mp4_reads_back_within_the_v3_quantization(tmp_path: Path) -> None:
    video = write_video(tmp_path / "flight.mp4", n_frames=15, fps=10)
    xyz, q = _flight(15, 10)
    write_parrot_track(video, CAMERA, xyz, q, xyz)
    found = read_telemetry(probe_video(video), system=SYSTEM)
    assert found.kind == "parrot" and found.frames_with_orientation == 15
    table = found.table
    error = np.abs(table[["x", "y", "z"]].to_numpy() - xyz)
    assert error[:, :2].max() < 0.02  # latitude, longitude: 2^-22 degrees, about 2.7 cm
    assert error[:, 2].max() <= 1 / 512 + 1e-9  # altitude: 1/256 m
    quats = table[["frame_quat_w", "frame_quat_x", "frame_quat_y", "frame_quat_z"]].to_numpy()
    assert _angle_deg(quats, q).max() < 0.01  # components: 2^-14
    fx, fy, cx, cy = table["camera_params"][0]
    assert (fx, fy) == pytest.approx((55.0, 55.0), rel=2e-4)  # fields of view: 1/256 degree
    assert (cx, cy) == (32.0, 24.0)


def test_a_gopro_mp4_reads_back_within_the_gps5_scale(tmp_path: Path) -> None:
    video = write_video(tmp_path / "GH010001.MP4", n_frames=25, fps=10)
    xyz, _ = _flight(25, 10)
    write_gopro_track(video, xyz)
    found = read_telemetry(probe_video(video), system=SYSTEM)
    assert found.kind == "gopro" and found.frames_with_position == 25
    assert found.frames_with_orientation == 0 and found.intrinsics == "guess"
    error = np.abs(found.table[["x", "y", "z"]].to_numpy() - xyz)
    assert error[:, :2].max() < 0.01  # latitude, longitude: 1e-7 degrees, about 1.1 cm
    assert error[:, 2].max() <= 5e-4 + 1e-9  # altitude: 1 mm


def test_a_per_frame_srt_reads_back_within_six_decimals(tmp_path: Path) -> None:
    video = write_video(tmp_path / "flight.mp4", n_frames=15, fps=10)
    xyz, _ = _flight(15, 10)
    times = frame_times_s(video)
    (tmp_path / "flight.SRT").write_text(srt_per_frame(CAMERA, xyz, times - times[0], 30.0))
    found = read_telemetry(probe_video(video), system=SYSTEM)
    assert found.kind == "srt" and found.frames_with_position == 15
    assert found.frames_with_orientation == 0
    error = np.abs(found.table[["x", "y", "z"]].to_numpy() - xyz)
    assert error[:, :2].max() < 0.06 and error[:, 2].max() <= 5e-4  # 1e-6 degree, 1 mm
    assert found.table["camera_params"][0][0] == pytest.approx(55.0, rel=3e-4)
    assert focal_35mm(CAMERA) == pytest.approx(55.0 * np.hypot(36, 24) / np.hypot(64, 48))


@pytest.mark.parametrize(
    ("focal", "read_fx"),
    [
        (SrtFocal("diagonal", 0.05), 55.0 * 1.05),
        (SrtFocal("width", 0.0), 55.0 * 36 / 64 * np.hypot(64, 48) / np.hypot(36, 24)),
    ],
)
def test_a_per_frame_srt_writes_the_focal_length_a_drone_would(
    tmp_path: Path, focal: SrtFocal, read_fx: float
) -> None:
    """A nominal value 5 % long reads 5 % long; a width-convention value read as rdc reads
    every 35 mm equivalent (against the diagonal) gives (fx * 36 / W) * diagonal_px / 43.27 mm."""
    video = write_video(tmp_path / "flight.mp4", n_frames=5, fps=10)
    xyz, _ = _flight(5, 10)
    times = frame_times_s(video)
    (tmp_path / "flight.SRT").write_text(srt_per_frame(CAMERA, xyz, times - times[0], 30.0, focal))
    fx = read_telemetry(probe_video(video), system=SYSTEM).table["camera_params"][0][0]
    assert fx == pytest.approx(read_fx, rel=3e-4)


def test_an_srt_focal_out_of_range_is_refused() -> None:
    with pytest.raises(ValueError, match="convention"):
        SrtFocal("height")
    with pytest.raises(ValueError, match="share"):
        SrtFocal("diagonal", 1.5)


def test_a_one_hz_srt_with_gimbal_angles_interpolates_to_every_frame(tmp_path: Path) -> None:
    video = write_video(tmp_path / "flight.mp4", n_frames=30, fps=10)  # 3 s: cues at 0, 1, 2
    xyz, q = _flight(30, 10)
    times = frame_times_s(video)
    text = srt_one_hz(xyz, q, times - times[0], xyz[0], 10.0)
    assert text.count("-->") == 3 and "G.PRY (" in text
    (tmp_path / "flight.SRT").write_text(text, encoding="utf-8")
    found = read_telemetry(probe_video(video), system=SYSTEM)
    assert found.kind == "srt" and found.frames_with_position == 30
    assert found.frames_with_orientation == 30 and not found.known_intrinsics
    table = found.table
    error = np.abs(table[["x", "y", "z"]].to_numpy() - xyz)
    interpolated = slice(0, 21)  # up to the last cue; after it, its value holds
    assert error[interpolated, :2].max() < 0.06 and error[interpolated, 2].max() < 0.011
    quats = table[["frame_quat_w", "frame_quat_x", "frame_quat_y", "frame_quat_z"]].to_numpy()
    assert _angle_deg(quats[interpolated], q[interpolated]).max() < 0.1  # 0.1 degree written
    assert table["camera_model"][0] == "OPENCV"  # no focal length in this form


def test_the_telemetry_of_each_video_and_the_scene_identity(tmp_path: Path) -> None:
    small = get_preset("small")
    with_metadata = [s.stem for s in small.videos if s.metadata]
    kinds = _telemetry_kinds(small, "mixed")
    assert [kinds[s] for s in with_metadata] == ["parrot", "srt_1hz", "srt", "csv"][
        : len(with_metadata)
    ]
    assert set(_telemetry_kinds(small, "srt").values()) == {"srt"}
    scene = tmp_path / "scene"
    (scene / "truth").mkdir(parents=True)
    info = {"format": "rdc-synthetic/1", "preset": "tiny", "seed": 0, "telemetry": "srt"}
    (scene / "truth" / "scene.json").write_text(json.dumps(info))
    assert _already_there(scene, get_preset("tiny"), 0, False, "srt")
    with pytest.raises(RdcError, match="telemetry srt"):
        _already_there(scene, get_preset("tiny"), 0, False, "csv")
    with pytest.raises(RdcError, match="SRT focal length"):  # an exact focal_len is there
        _already_there(scene, get_preset("tiny"), 0, False, "srt", SrtFocal("width"))


def test_the_cli_refuses_an_unknown_telemetry(tmp_path: Path) -> None:
    status, _, err = run_module("rdc.cli.synthetic", "--out", tmp_path / "x", "--telemetry", "gps")
    assert status == 2 and "invalid choice: 'gps'" in err


@pytest.mark.slow
def test_the_tiny_scene_with_mixed_telemetry(tmp_path: Path) -> None:
    out = tmp_path / "tiny"
    status, _, err = run_module(
        "rdc.cli.synthetic", "--preset", "tiny", "--out", out, "--telemetry", "mixed"
    )
    assert status == 0, err
    scene = json.loads((out / "truth" / "scene.json").read_text())
    assert scene["telemetry"] == "mixed"
    for stem, video in scene["videos"].items():
        info = probe_video(out / "Input" / video["path"])
        found = read_telemetry(info, system=SYSTEM)
        assert found.kind == {"parrot": "parrot", "srt_1hz": "srt"}[video["telemetry"]], stem
        assert found.frames_with_position == info.n_frames
        truth = np.loadtxt(out / "truth" / stem / "cam_from_world.txt")
        rotations = Rotation.from_quat(truth[:, 1:5], scalar_first=True).as_matrix()
        centres = -np.einsum("nji,nj->ni", rotations, truth[:, 5:8]) + scene["centroid"]
        error = np.linalg.norm(found.table[["x", "y", "z"]].to_numpy() - centres, axis=1)
        assert np.median(error) < 4 * scene["noise"]["gps_sigma_m"], stem
