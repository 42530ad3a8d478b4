"""Real captures of the synthetic videos (`rdc.synthetic.capture`, `--capture`): a rolling
shutter whose rows' truth depth comes from their own poses, motion blur, exposure gains, a
telemetry clock offset and an altitude bias; the ideal capture changes nothing.

The scenes here are a smaller `tiny` (96 x 72 videos of 15 frames, one picture a flight,
a few thousand lidar points, no GPS or attitude noise), a few seconds each."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from rdc.errors import RdcError
from rdc.frames import cam_from_world_from_ned_quat, camera_centre, rotation_angle_deg
from rdc.synthetic.cameras import video_camera
from rdc.synthetic.capture import (
    Capture,
    FrameExposure,
    render_exposed,
    row_times,
    sample_offsets,
    samples_for,
)
from rdc.synthetic.generate import _already_there, generate
from rdc.synthetic.presets import Preset
from rdc.synthetic.render import RayCaster, Renderer
from rdc.synthetic.scene import build_scene
from rdc.synthetic.seeding import rng_for
from rdc.synthetic.texture import TextureBank
from rdc.synthetic.trajectories import video_path
from rdc.synthetic.truth import SceneTruth, VideoTruth, load_truth, read_mesh_ply
from tests.synthetic.synthetic_support import micro_preset

FPS = 30


def _micro() -> Preset:
    return micro_preset("micro", gps_noise_m=0.0, orientation_noise_deg=0.0)


TELEMETRY_ONLY = Capture(
    telemetry_offset_s=(0.15, 0.15), altitude_bias_m=4.0, altitude_bias_video="flight_02"
)
CAPTURES = {
    "default": None,
    "ideal": Capture.ideal(),
    "telemetry": TELEMETRY_ONLY,
    "rolling": Capture(readout_s=0.03),
}


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("capture")
    return {
        name: generate(root / name, _micro(), 0, workers=1, capture=capture)
        for name, capture in CAPTURES.items()
    }


def _digests(root: Path, pattern: str = "*") -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob(pattern)) if p.is_file()}  # fmt: skip


def test_the_ideal_capture_is_no_capture_bit_for_bit(scenes: dict[str, Path]) -> None:
    default, ideal = _digests(scenes["default"]), _digests(scenes["ideal"])
    assert default == ideal
    assert not any(name.endswith("capture.txt") for name in default)
    assert "capture" not in load_truth(scenes["default"] / "truth").scene


def test_telemetry_effects_leave_the_images_and_the_truth_alone(scenes: dict[str, Path]) -> None:
    ideal, telemetry = scenes["default"], scenes["telemetry"]
    for pattern in ("*.mp4", "*.npy", "cam_from_world.txt", "*.jpg", "*.las"):
        assert _digests(ideal, pattern) == _digests(telemetry, pattern), pattern
    assert _digests(ideal, "*.csv") != _digests(telemetry, "*.csv")


def _interpolated(video: VideoTruth, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The truth poses (frame i at (i - 1) / fps) interpolated at `times_s` by cubic splines
    (of the rotations and of the centres): within a fraction of a millimetre over a 33 ms
    step, where a short orbit's altitude accelerates by 15 m/s2."""
    frame_times = (np.array(video.frames) - 1) / FPS
    rotations = Rotation.from_matrix(video.cam_from_world_r)
    r = RotationSpline(frame_times, rotations)(times_s).as_matrix()
    centres = camera_centre(video.cam_from_world_r, video.cam_from_world_t)
    c = CubicSpline(frame_times, centres)(times_s)
    return r, c


def test_telemetry_holds_the_state_at_the_frame_time_plus_the_offset(
    scenes: dict[str, Path],
) -> None:
    truth = load_truth(scenes["telemetry"] / "truth")
    for stem, bias in (("flight_01", 0.0), ("flight_02", 4.0)):
        video = truth.video(stem)
        info = video.info["capture"]
        assert info["telemetry_offset_s"] == 0.15 and info["altitude_bias_m"] == bias
        table = pd.read_csv(scenes["telemetry"] / "Input" / str(video.info["metadata"]))
        times = table["time"].to_numpy() / 1e6
        assert np.allclose(times, (np.array(video.frames) - 1) / FPS, atol=1e-6)
        inside = times + 0.15 <= times[-1]  # where the truth poses interpolate
        written = table[["x", "y", "z"]].to_numpy()[inside] - truth.centroid
        r, c = _interpolated(video, times[inside] + 0.15)
        error = written - c
        assert np.abs(error[:, :2]).max() < 2e-3
        assert np.abs(error[:, 2] - bias).max() < 2e-3
        at_frame = camera_centre(video.cam_from_world_r, video.cam_from_world_t)[inside]
        assert np.linalg.norm((written - at_frame)[:, :2], axis=1).min() > 0.3  # 2 m/s or more
        q = table[["frame_quat_w", "frame_quat_x", "frame_quat_y", "frame_quat_z"]].to_numpy()
        angles = rotation_angle_deg(r, cam_from_world_from_ned_quat(q[inside]))
        assert angles.max() < 0.02
        frame_angles = rotation_angle_deg(video.cam_from_world_r[inside], r)
        assert np.median(frame_angles) > 10 * angles.max()


def _row_depth(caster: RayCaster, video: VideoTruth, row: int, r: np.ndarray, c: np.ndarray):
    w = video.camera.width
    rays = video.camera.pixel_rays()[row * w : (row + 1) * w]
    return caster.cast(c, rays @ r)[1]


def _agreement(depth: np.ndarray, expected: np.ndarray) -> tuple[float, float]:
    """Share of the pixels where both are finite or both not, and the median relative
    difference where both are finite."""
    both = np.isfinite(depth) & np.isfinite(expected)
    same_sky = float(np.mean(np.isfinite(depth) == np.isfinite(expected)))
    return same_sky, float(np.median(np.abs(depth[both] - expected[both]) / expected[both]))


def test_each_row_truth_depth_is_from_its_own_time(scenes: dict[str, Path]) -> None:
    """The truth depth's top and bottom rows: what a render of that row alone sees from the
    pose 15 ms before and after the frame's (readout 30 ms), not from the frame's pose."""
    truth = load_truth(scenes["rolling"] / "truth")
    caster = RayCaster(read_mesh_ply(truth.root / "mesh.ply"))
    for stem in truth.video_stems:
        video = truth.video(stem)
        h = video.camera.height
        for frame in (4, 8, 12):
            depth = video.depth(frame)
            t = (frame - 1) / FPS
            times = row_times(t, 0.03, h)
            assert times[0] == pytest.approx(t - 0.015) and times[-1] == pytest.approx(t + 0.015)
            r, c = _interpolated(video, times[[0, h - 1]])
            at_frame = (
                video.cam_from_world_r[frame - 1],
                camera_centre(video.cam_from_world_r[frame - 1], video.cam_from_world_t[frame - 1]),
            )
            for k, row in enumerate((0, h - 1)):
                expected = _row_depth(caster, video, row, r[k], c[k])
                same_sky, error = _agreement(depth[row], expected)
                assert same_sky > 0.98 and error < 1e-5, (stem, frame, row, error)
                _, frame_error = _agreement(depth[row], _row_depth(caster, video, row, *at_frame))
                assert frame_error > 10 * max(error, 1e-6), (stem, frame, row, frame_error)


def test_the_ideal_scene_refuses_a_real_capture(scenes: dict[str, Path]) -> None:
    scene, preset = scenes["default"], _micro()
    assert _already_there(scene, preset, 0, False, capture=Capture.ideal())
    with pytest.raises(RdcError, match="ideal capture"):
        _already_there(scene, preset, 0, False, capture=Capture.real())
    assert _already_there(scenes["rolling"], preset, 0, False, capture=Capture(readout_s=0.03))


def test_a_capture_that_does_not_fit_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RdcError, match="longer than a frame"):
        generate(tmp_path / "x", _micro(), 0, capture=Capture(exposure_s=0.05))
    with pytest.raises(RdcError, match="no video 'flight_09'"):
        generate(tmp_path / "x", _micro(), 0, capture=Capture(altitude_bias_video="flight_09"))
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="readout_s"):
        Capture(readout_s=-0.01)
    with pytest.raises(ValueError, match="telemetry_offset_s"):
        Capture(telemetry_offset_s=(0.2, 0.1))


# --- Rendering one frame in the test's process ----------------------------------------------


@pytest.fixture(scope="module")
def flyover() -> tuple[Renderer, FrameExposure]:
    """A renderer of the micro scene and the middle frame of its flyover, no effect."""
    preset = _micro()
    scene = build_scene(preset, 0)
    renderer = Renderer(scene.mesh, TextureBank(preset.texture_size, preset.site_m + 40, 0))
    spec = preset.videos[1]

    def cast(origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        return renderer.caster.cast(origins, directions)[1]

    flight = video_path(spec, preset, scene, rng_for(0, "video", spec.stem), cast)
    assert flight.path is not None
    return renderer, FrameExposure(flight.path, 7 / FPS, 0.0, 0.0, (1.0, 1.0, 1.0))


def _laplacian_variance(rgb: np.ndarray) -> float:
    grey = rgb.astype(np.float64).mean(axis=2)
    lap = grey[1:-1, :-2] + grey[1:-1, 2:] + grey[:-2, 1:-1] + grey[2:, 1:-1] - 4 * grey[1:-1, 1:-1]
    return float(lap.var())


def test_motion_blur_lowers_the_sharpness_with_the_exposure(
    flyover: tuple[Renderer, FrameExposure],
) -> None:
    """A narrow camera (about 3 px of motion over 1/30 s): the longer the exposure, the more
    sub-samples and the lower the Laplacian's variance; the truth depth stays the
    mid-exposure one."""
    renderer, frame = flyover
    camera = video_camera((160, 120), 30.0)
    sharp_rgb, sharp_depth, k = render_exposed(renderer, camera, frame)
    assert k == 1
    sharpness, samples = [], []
    for exposure in (1 / 240, 1 / 120, 1 / 60, 1 / 30):
        rgb, depth, k = render_exposed(renderer, camera, replace(frame, exposure_s=exposure))
        assert np.array_equal(depth, sharp_depth, equal_nan=True)
        sharpness.append(_laplacian_variance(rgb) / _laplacian_variance(sharp_rgb))
        samples.append(k)
    assert samples == sorted(samples) and samples[0] == 1 and samples[-1] >= 3, samples
    for k, value in zip(samples, sharpness, strict=True):
        assert (value == 1.0) == (k == 1), (samples, sharpness)  # under a pixel: one sample
    blurred = [value for k, value in zip(samples, sharpness, strict=True) if k > 1]
    assert len(blurred) >= 2 and blurred == sorted(blurred, reverse=True), sharpness
    assert blurred[0] > blurred[-1] + 0.05 and blurred[-1] < 0.8, sharpness


def test_gains_scale_the_light_before_quantization(
    flyover: tuple[Renderer, FrameExposure],
) -> None:
    renderer, frame = flyover
    camera = video_camera((64, 48), 70.0)
    plain, _, _ = render_exposed(renderer, camera, frame)
    gained, _, _ = render_exposed(renderer, camera, replace(frame, gains=(1.1, 1.0, 0.85)))
    lit = (plain > 20).all(axis=2) & (plain < 200).all(axis=2)  # never clipped
    ratio = gained[lit].astype(np.float64).sum(axis=0) / plain[lit].astype(np.float64).sum(axis=0)
    assert ratio == pytest.approx([1.1, 1.0, 0.85], abs=0.01)
    assert np.array_equal(gained[..., 1], plain[..., 1])


def test_sub_samples_and_row_times() -> None:
    assert [samples_for(b) for b in (0.0, 0.9, 1.0, 1.5, 3.0, 3.2, 100.0)] == [1, 1, 1, 3, 3, 5, 15]
    assert list(sample_offsets(3)) == pytest.approx([-1 / 3, 0.0, 1 / 3])
    assert sample_offsets(5)[2] == 0.0
    times = row_times(1.0, 0.03, 5)
    assert list(times) == pytest.approx([0.985, 0.9925, 1.0, 1.0075, 1.015])


def test_truth_of_a_real_capture(scenes: dict[str, Path]) -> None:
    truth: SceneTruth = load_truth(scenes["rolling"] / "truth")
    assert truth.scene["capture"]["readout_s"] == 0.03
    table = np.loadtxt(truth.root / "flight_01" / "capture.txt")
    assert table.shape == (15, 6)
    assert np.allclose(table[:, 1], np.arange(15) / FPS) and np.all(table[:, 2:5] == 1.0)
    assert np.all(table[:, 5] == 1)  # no exposure: one sample


def test_the_cli_builds_the_capture_and_refuses_bad_values(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from rdc.cli.synthetic import build_parser, capture_from_args

    parser = build_parser()
    assert capture_from_args(parser.parse_args(["--out", "x"])) == Capture.ideal()
    real = capture_from_args(parser.parse_args(["--out", "x", "--capture", "real"]))
    assert real == Capture.real() and real.readout_s == 0.03 and real.exposure_s == 0.01
    args = ["--out", "x", "--capture", "real", "--telemetry_offset_s", "0.15", "--readout_s", "0"]
    chosen = capture_from_args(parser.parse_args(args))
    assert chosen == replace(Capture.real(), telemetry_offset_s=(0.15, 0.15), readout_s=0.0)
    only = capture_from_args(parser.parse_args(["--out", "x", "--altitude_bias_m", "-2.5"]))
    assert only == Capture(altitude_bias_m=-2.5)
    for option, value in (("--readout_s", "-0.01"), ("--exposure_drift", "0.9")):
        with pytest.raises(SystemExit) as stopped:
            parser.parse_args(["--out", "x", option, value])
        assert stopped.value.code == 2
        assert f"option {option}: must be >= 0 and <= " in capsys.readouterr().err


def test_the_demo_takes_a_capture(capsys: pytest.CaptureFixture[str]) -> None:
    from rdc.cli.main_pipeline import build_parser

    parser = build_parser()
    assert parser.parse_args(["--demo", "d"]).demo_capture == "ideal"
    assert parser.parse_args(["--demo", "d", "--demo_capture", "real"]).demo_capture == "real"
    with pytest.raises(SystemExit):
        parser.parse_args(["--demo", "d", "--demo_capture", "blurry"])
    assert "invalid choice: 'blurry'" in capsys.readouterr().err


def test_the_demo_generates_with_a_capture_given_as_such(tmp_path: Path) -> None:
    """`run_demo(capture=Capture(...))` (`benchmarks/capture_ablation.py`'s single effects)
    generates with that capture: a scene of it is taken as there (the pipeline then stops
    on its empty input), one of another capture is refused."""
    from rdc.demo import run_demo
    from rdc.synthetic.generate import FORMAT

    capture = Capture(readout_s=0.03)
    truth = tmp_path / "scene" / "truth"
    truth.mkdir(parents=True)
    (tmp_path / "scene" / "Input").mkdir()
    scene = {"format": FORMAT, "preset": "tiny", "seed": 0, "capture": capture.to_json()}
    (truth / "scene.json").write_text(json.dumps(scene))
    for other in ("ideal", Capture(readout_s=0.02)):
        with pytest.raises(RdcError, match="holds another synthetic scene"):
            run_demo(tmp_path, preset="tiny", capture=other)
    with pytest.raises(RdcError) as stopped:
        run_demo(tmp_path, preset="tiny", capture=capture)
    assert "holds another synthetic scene" not in str(stopped.value)
    assert "Input" in str(stopped.value)
