"""`extract_video_with_gps.py`: every extracted frame's EXIF position is the telemetry's at
the frame's time (a Parrot track written by rdc's synthetic writers, a metadata CSV, real
DJI SRT sidecars), frames without a fix get none, `--fps` resamples, the image data is the
plain extraction's, and bad input is refused."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from rdc.cli.extract_video_with_gps import main
from rdc.media.exif import read_gps
from rdc.media.extraction import extract_frames
from rdc.media.gps import gps_to_system
from rdc.media.probe import probe_video
from rdc.media.telemetry.dji_srt import read_srt
from rdc.media.telemetry.parrot import MIME_V3
from rdc.media.telemetry.sources import read_telemetry
from rdc.synthetic.mp4_writer import add_metadata_track
from rdc.synthetic.parrot_writer import encode_v3
from rdc.synthetic.telemetry import frame_times_s
from tests.media.helpers import write_video

SYSTEM = "epsg:2154"
DEG = 1e-9  # EXIF holds 1e-6 arcsecond, 2.8e-10 degree
Q = (0.5, 0.5, -0.5, 0.5)


def _parrot_video(path: Path, n: int = 12, lost: int = 4) -> Path:
    """A Parrot video south and west (Chile), below sea level at first; record `lost`
    without a GPS fix."""
    write_video(path, n_frames=n, fps=10)
    samples = [
        encode_v3(
            latitude=-33.45 - i * 1e-5 if i != lost else None,
            longitude=-70.66 - i * 2e-5 if i != lost else None,
            altitude_m=-3.0 + i,
            frame_quat=Q,
            speed_ned=(1.0, 0.0, 0.0),
        )
        for i in range(n)
    ]
    add_metadata_track(path, samples, frame_times_s(path), MIME_V3)
    return path


def _frames(folder: Path, stem: str) -> list[Path]:
    return sorted(folder.glob(f"{stem}_*.jpg"))


def _without_exif(jpeg: bytes) -> bytes:
    """`jpeg` without its APP1 segment (the one after its JFIF segment)."""
    at = 4 + int.from_bytes(jpeg[4:6], "big")  # after SOI and APP0
    assert jpeg[at : at + 2] == b"\xff\xe1"
    return jpeg[:at] + jpeg[at + 2 + int.from_bytes(jpeg[at + 2 : at + 4], "big") :]


def _number(frame: Path) -> int:
    return int(frame.stem.rsplit("_", 1)[1])


def test_parrot_frames_get_the_tracks_positions_and_the_lost_fix_none(tmp_path: Path) -> None:
    video = _parrot_video(tmp_path / "in" / "flights" / "anafi.mp4")
    truth = read_telemetry(probe_video(video), system=SYSTEM).table
    out = tmp_path / "out"
    assert main(["--input", str(tmp_path / "in"), "--output_folder", str(out), "-q"]) == 0
    folder = out / "flights" / "anafi"
    frames = _frames(folder, "anafi")
    assert [_number(f) for f in frames] == list(range(1, 13))
    for frame in frames:
        row = truth.iloc[_number(frame) - 1]
        found = read_gps(frame)
        if _number(frame) == 5:  # record 4 (0-based) has no fix
            assert found is None
            continue
        assert found is not None
        assert found[0] == pytest.approx(row["location_latitude"], abs=DEG)
        assert found[1] == pytest.approx(row["location_longitude"], abs=DEG)
        assert found[2] == pytest.approx(row["location_altitude"], abs=1e-4)
    assert read_gps(frames[0])[:2] == pytest.approx((-33.45, -70.66), abs=1e-7)  # type: ignore[index]
    assert read_gps(frames[0])[2] == pytest.approx(-3.0, abs=1 / 256)  # type: ignore[index]
    listed = (folder / "images.txt").read_text().splitlines()
    assert listed == [f"../out/flights/anafi/{f.name}" for f in frames]  # relative to --input
    # the image data is the plain extraction's, not re-encoded
    plain = extract_frames(video, tmp_path / "plain")
    for a, b in zip(plain, frames, strict=True):
        assert np.array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))
        got = b.read_bytes() if _number(b) == 5 else _without_exif(b.read_bytes())
        assert got == a.read_bytes()


def test_fps_keeps_the_first_frame_of_each_interval_and_origin_sets_the_list(
    tmp_path: Path,
) -> None:
    video = _parrot_video(tmp_path / "anafi.mp4", lost=-1)
    truth = read_telemetry(probe_video(video), system=SYSTEM).table
    out = tmp_path / "out"
    argv = ["--input", str(video), "--output_folder", str(out), "--fps", "4", "--origin", str(out)]
    assert main([*argv, "-q"]) == 0
    folder = out / "anafi_4fps"
    frames = _frames(folder, "anafi")
    # frames at 0.0, 0.1, ... 1.1 s: the first of each quarter second
    assert [_number(f) for f in frames] == [1, 4, 6, 9, 11]
    for frame in frames:
        row = truth.iloc[_number(frame) - 1]
        found = read_gps(frame)
        assert found is not None
        assert found[0] == pytest.approx(row["location_latitude"], abs=DEG)
    assert (folder / "images.txt").read_text() == "".join(f"anafi_4fps/{f.name}\n" for f in frames)
    # again: the folder is replaced whole
    assert main([*argv, "-q"]) == 0
    assert _frames(folder, "anafi") == frames


def test_a_metadata_csvs_positions_come_back_from_the_system(tmp_path: Path) -> None:
    video = write_video(tmp_path / "in" / "clip.mp4", n_frames=6, fps=10)
    lat, lon, alt = 45.0 + np.arange(6) * 1e-4, np.full(6, 6.5), 300.0 - np.arange(6)
    xyz = gps_to_system(lat, lon, alt, SYSTEM)
    valid = np.array([1, 1, 0, 1, 1, 1])
    pd.DataFrame(
        {
            "time": np.arange(6) * 100_000,
            "camera_model": "PINHOLE",
            "camera_params": "(50.0, 50.0, 32.0, 24.0)",
            "x": np.where(valid, xyz[:, 0], np.nan),
            "y": np.where(valid, xyz[:, 1], np.nan),
            "z": np.where(valid, xyz[:, 2], np.nan),
            "frame_quat_w": 1.0,
            "frame_quat_x": 0.0,
            "frame_quat_y": 0.0,
            "frame_quat_z": 0.0,
            "location_valid": valid,
        }
    ).to_csv(tmp_path / "in" / "clip_metadata.csv", index=False)
    out = tmp_path / "out"
    assert main(["--input", str(video), "--output_folder", str(out), "-q"]) == 0
    for k, frame in enumerate(_frames(out / "clip", "clip")):
        found = read_gps(frame)
        if not valid[k]:
            assert found is None
            continue
        assert found == pytest.approx((lat[k], lon[k], alt[k]), abs=1e-8)


@pytest.mark.parametrize(
    ("srt", "fps", "n_frames"),
    [
        ("air2s.srt", 30, 17),  # one cue a frame: each frame its cue's position
        ("p4_rtk.SRT", 2, 8),  # 1 Hz, south and west: positions between the two cues
    ],
)
def test_real_dji_srt_positions_at_each_frames_time(
    tmp_path: Path, real_data_dir: Path, srt: str, fps: int, n_frames: int
) -> None:
    video = write_video(tmp_path / "in" / "DJI_0001.mp4", n_frames=n_frames, fps=fps)
    sidecar = tmp_path / "in" / f"DJI_0001{Path(srt).suffix}"
    shutil.copy(real_data_dir / "telemetry" / "dji" / srt, sidecar)
    cues = read_srt(sidecar)
    out = tmp_path / "out"
    assert main(["--input", str(tmp_path / "in"), "--output_folder", str(out), "-q"]) == 0
    frames = _frames(out / "DJI_0001", "DJI_0001")
    assert len(frames) == n_frames
    times = probe_video(video).time_us * 1e-6
    for frame, t in zip(frames, times, strict=True):
        found = read_gps(frame)
        assert found is not None and found[2] is not None
        if fps == 30:
            k = int(np.argmin(np.abs(cues.start_s - t)))
            expected = (cues.latitude[k], cues.longitude[k], cues.altitude_m[k])
        else:
            expected = tuple(
                float(np.interp(t, cues.start_s, values))
                for values in (cues.latitude, cues.longitude, cues.altitude_m)
            )
        assert found[:2] == pytest.approx(expected[:2], abs=DEG)
        assert found[2] == pytest.approx(expected[2], abs=1e-4)
    first = read_gps(frames[0])
    assert first is not None and first[:2] == pytest.approx(
        (cues.latitude[0], cues.longitude[0]), abs=DEG
    )


def test_a_video_without_telemetry_gets_frames_without_gps(tmp_path: Path) -> None:
    video = write_video(tmp_path / "plain.mp4", n_frames=3)
    assert main(["--input", str(video), "--output_folder", str(tmp_path / "out"), "-q"]) == 0
    frames = _frames(tmp_path / "out" / "plain", "plain")
    assert len(frames) == 3 and all(read_gps(f) is None for f in frames)


def test_bad_input_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "notes.txt").write_text("no video")
    assert main(["--input", str(tmp_path / "in"), "--output_folder", str(tmp_path / "o")]) == 2
    assert "no video (.mp4, .MP4) in this folder" in capsys.readouterr().err
    inside = ["--input", str(tmp_path / "in"), "--output_folder", str(tmp_path / "in" / "o")]
    assert main(inside) == 2
    assert "inside the input folder" in capsys.readouterr().err
    assert main(["--input", str(tmp_path / "none.mp4"), "--output_folder", "o"]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert main(["--input", str(tmp_path / "in"), "--output_folder", "o", "--fps", "0"]) == 2
    assert not (tmp_path / "o").exists()
