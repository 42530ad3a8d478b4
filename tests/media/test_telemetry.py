"""The one telemetry reader: records placed on frames, the sources' order, Parrot tracks and
SRT files read into the metadata table, calibrations, bad input, and the CSV command."""

from __future__ import annotations

import logging
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from rdc.cli import telemetry as telemetry_cli
from rdc.cli.telemetry import TELEMETRY_COLUMNS
from rdc.errors import RdcError
from rdc.media.gps import gps_to_system
from rdc.media.probe import probe_video
from rdc.media.telemetry.parrot import MIME_V3
from rdc.media.telemetry.sources import (
    Telemetry,
    frames_from_telemetry,
    gimbal_quaternions,
    read_parrot_track,
    read_telemetry,
)
from rdc.synthetic.mp4_writer import add_metadata_track
from rdc.synthetic.parrot_writer import encode_v3
from rdc.synthetic.telemetry import frame_times_s
from tests.media.helpers import write_video
from tests.media.test_parrot_metadata import OFFICIAL_V3

PROJECT_ROOT = Path(__file__).resolve().parents[2]
SYSTEM = "epsg:2154"
Q = (0.5, 0.5, -0.5, 0.5)


def _telemetry(times: list[float], lat: list[float], end: list[float] | None = None) -> Telemetry:
    n = len(times)
    nan = np.full(n, np.nan)
    return Telemetry(
        source="srt",
        path=Path("x.SRT"),
        description="test",
        number=np.arange(1, n + 1),
        time_s=np.array(times, dtype=float),
        latitude=np.array(lat, dtype=float),
        longitude=np.full(n, 2.0),
        altitude_m=np.full(n, 100.0),
        location_valid=np.isfinite(np.array(lat, dtype=float)),
        quat=gimbal_quaternions(np.column_stack([np.arange(n) * 10.0, np.full(n, -30.0), nan])),
        gimbal_deg=np.full((n, 3), np.nan),
        hfov_deg=nan.copy(),
        vfov_deg=nan.copy(),
        focal_35mm=nan.copy(),
        speed_ned=np.full((n, 3), np.nan),
        end_s=None if end is None else np.array(end, dtype=float),
    )


def test_per_frame_records_go_to_the_nearest_frame_and_never_beyond() -> None:
    frames = np.arange(10) / 10
    placed = frames_from_telemetry(_telemetry([0.0, 0.1, 0.2, 0.31], [1, 2, 3, 4]), frames)
    assert placed.covered.tolist() == [True] * 4 + [False] * 6
    assert placed.latitude[:4].tolist() == [1, 2, 3, 4]
    assert np.isnan(placed.latitude[4:]).all() and not placed.location_valid[4:].any()


def test_sparse_records_are_interpolated_not_extrapolated_nor_across_gaps() -> None:
    frames = np.arange(0, 80) / 10  # 0 .. 7.9 s
    lat = [10.0, 11.0, np.nan, 13.0, 14.0, 15.0]
    times = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    placed = frames_from_telemetry(_telemetry(times, lat, [t + 1 for t in times]), frames)
    assert not placed.covered[frames < 1.0].any()  # before the first cue
    assert placed.latitude[15] == pytest.approx(10.5)
    assert not placed.location_valid[(frames > 2.0) & (frames < 4.0)].any()  # next to no fix
    assert placed.location_valid[30] is np.False_ and placed.location_valid[40]
    assert placed.latitude[45] == pytest.approx(13.5)
    assert placed.latitude[65] == pytest.approx(15.0)  # the last cue holds until its end
    assert not placed.covered[frames >= 7.0].any()
    q = placed.quat[15]  # slerp: gimbal yaw 5 degrees halfway between 0 and 10
    yaw = Rotation.from_quat(q, scalar_first=True).as_euler("ZYX", degrees=True)[0]
    assert yaw == pytest.approx(5.0, abs=1e-6)
    gap = frames_from_telemetry(_telemetry([0.0, 1.0, 2.0, 9.0], [1, 2, 3, 4]), frames)
    assert gap.covered[frames <= 2.0].all() and not gap.covered[(frames > 2.0)].any()


def test_gimbal_angles_are_dji_s_yaw_from_north_and_pitch_from_the_horizontal() -> None:
    q = gimbal_quaternions([[0.0, -90.0, 0.0], [90.0, 0.0, 0.0], [45.0, -30.0, np.nan]])
    forward = Rotation.from_quat(q[:2], scalar_first=True).apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(forward, [[0, 0, 1], [0, 1, 0]], atol=1e-12)  # down; east
    assert np.isfinite(q[2]).all()
    assert np.isnan(gimbal_quaternions([[np.nan, -90.0, 0.0]])).all()


def _parrot_video(path: Path, n: int = 12, *, bad: tuple[int, ...] = (), lost: int = -1) -> Path:
    """A video with a Parrot v3 track: one record a frame moving north 1 m a frame."""
    write_video(path, n_frames=n, fps=10)
    times = frame_times_s(path)
    samples = []
    for i in range(n):
        if i in bad:
            samples.append(b"\x12\x34" + bytes(70))
            continue
        fix = i != lost
        samples.append(
            encode_v3(
                latitude=48.8 + i * 1e-5 if fix else None,
                longitude=2.3 if fix else None,
                altitude_m=-5.0 + i,
                frame_quat=Q,
                speed_ned=(1.1, 0.0, -10.0),
                hfov_deg=60.0,
                vfov_deg=45.0,
            )
        )
    add_metadata_track(path, samples, times, MIME_V3)
    return path


def test_a_parrot_video_reads_to_positions_orientations_and_intrinsics(tmp_path: Path) -> None:
    video = _parrot_video(tmp_path / "anafi.mp4")
    info = probe_video(video)
    found = read_telemetry(info, system=SYSTEM)
    assert found.kind == "parrot" and found.known_intrinsics
    assert found.frames_with_position == 12 and found.frames_with_orientation == 12
    table = found.table
    k = np.arange(12)
    truth = gps_to_system(48.8 + k * 1e-5, np.full(12, 2.3), -5.0 + k, SYSTEM)
    np.testing.assert_allclose(table[["x", "y", "z"]].to_numpy(), truth, atol=0.03)
    np.testing.assert_allclose(table["z"], -5.0 + np.arange(12), atol=1 / 256)  # signed
    np.testing.assert_allclose(table[["frame_quat_w", "frame_quat_x"]].to_numpy()[0], Q[:2])
    fx, fy, cx, cy = table["camera_params"][0]
    assert fx == pytest.approx(64 / (2 * np.tan(np.radians(30.0))), rel=1e-4)
    assert fy == pytest.approx(48 / (2 * np.tan(np.radians(22.5))), rel=1e-4)
    assert (cx, cy) == (32.0, 24.0) and table["camera_model"][0] == "PINHOLE"


def test_parrot_records_without_fix_get_positions_from_their_speed(tmp_path: Path) -> None:
    video = _parrot_video(tmp_path / "lost.mp4", lost=5)
    table = read_telemetry(probe_video(video), system=SYSTEM).table
    assert not table["location_valid"][5] and table["location_valid"].sum() == 11
    assert np.isfinite(table.loc[5, ["x", "y", "z"]].to_numpy(dtype=float)).all()


def test_few_bad_parrot_records_are_skipped_most_refuse_the_video(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    video = _parrot_video(tmp_path / "few.mp4", bad=(3, 7))
    with caplog.at_level(logging.WARNING):
        found = read_telemetry(probe_video(video), system=SYSTEM)
    assert "2 bad records skipped: record 4, 8" in caplog.text and "few.mp4" in caplog.text
    assert found.frames_with_position == 10
    assert not found.table["location_valid"][[3, 7]].any()
    most = _parrot_video(tmp_path / "most.mp4", bad=tuple(range(1, 12)))
    with pytest.raises(RdcError, match=r"most\.mp4: 11 of 12 records do not decode .*record 2"):
        read_telemetry(probe_video(most), system=SYSTEM)


def _srt(path: Path, n: int, step: float = 0.1) -> Path:
    cues = []
    for k in range(n):
        a, b = round(k * step * 1000), round((k + 1) * step * 1000)
        start = f"00:00:{a // 1000:02d},{a % 1000:03d}"
        end = f"00:00:{b // 1000:02d},{b % 1000:03d}"
        cues.append(
            f"{k + 1}\n{start} --> {end}\n"
            f"[focal_len: 24.00] [latitude: {45 + k * 1e-5:.6f}] [longitude: 6.000000] "
            f"[rel_alt: 5.0 abs_alt: {300 + k:.3f}]\n"
        )
    path.write_text("\n".join(cues))
    return path


def test_the_sources_order_and_a_forced_source(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    video = _parrot_video(tmp_path / "clip.mp4")
    info = probe_video(video)
    _srt(tmp_path / "clip.SRT", 12)
    assert read_telemetry(info, system=SYSTEM).kind == "parrot"
    srt = read_telemetry(info, source="srt", system=SYSTEM)
    assert srt.kind == "srt" and srt.frames_with_position == 12
    assert srt.frames_with_orientation == 0 and srt.intrinsics == "telemetry"
    f = srt.table["camera_params"][0][0]
    assert f == pytest.approx(24.0 * np.hypot(64, 48) / np.hypot(36, 24))
    np.testing.assert_allclose(srt.table["z"], 300 + np.arange(12))
    csv = tmp_path / "clip_metadata.csv"
    table = read_telemetry(info, source="parrot", system=SYSTEM).table
    table.assign(camera_params=[str(p) for p in table["camera_params"]]).to_csv(csv, index=False)
    assert read_telemetry(info, system=SYSTEM).kind == "csv"
    assert read_telemetry(info, source="none").kind == "none"
    plain = probe_video(write_video(tmp_path / "plain.mp4", n_frames=5))
    with caplog.at_level(logging.WARNING):
        forced = read_telemetry(plain, source="parrot")
    assert forced.kind == "none" and forced.intrinsics == "guess"
    assert "--metadata_source parrot, but the video has no Parrot metadata track" in caplog.text
    assert forced.table["location_valid"].sum() == 0


def test_a_calibration_file_gives_the_camera(tmp_path: Path) -> None:
    video = _parrot_video(tmp_path / "cal.mp4")
    info = probe_video(video)
    calibration = tmp_path / "cal_calibration.txt"
    calibration.write_text("# COLMAP\n1 OPENCV 64 48 50 51 32 24 0.01 0.0 0 0\n")
    found = read_telemetry(info, system=SYSTEM)
    assert found.kind == "parrot" and found.intrinsics == "calibration"
    assert found.table["camera_model"][0] == "OPENCV"
    assert found.table["camera_params"][0] == (50, 51, 32, 24, 0.01, 0, 0, 0)
    csv = tmp_path / "cal_metadata.csv"  # a CSV's camera gives way to the calibration too
    table = found.table.assign(camera_model="PINHOLE", camera_params="(40, 40, 32, 24)")
    table.to_csv(csv, index=False)
    from_csv = read_telemetry(info, system=SYSTEM)
    assert from_csv.kind == "csv" and from_csv.intrinsics == "calibration"
    assert from_csv.table["camera_params"][0] == (50, 51, 32, 24, 0.01, 0, 0, 0)
    csv.unlink()
    plain = probe_video(write_video(tmp_path / "plain.mp4", n_frames=5))
    (tmp_path / "plain_calibration.txt").write_text("PINHOLE 64 48 50 50 32 24\n")
    without_telemetry = read_telemetry(plain, system=SYSTEM)
    assert without_telemetry.kind == "none" and without_telemetry.intrinsics == "calibration"
    calibration.write_text("PINHOLE 640 480 500 500 320 240\n")
    with pytest.raises(RdcError, match="calibration is for 640x480, the video is 64x48"):
        read_telemetry(info, system=SYSTEM)


def _command(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rdc.cli.telemetry", *map(str, args)],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
    )


def test_the_telemetry_command(tmp_path: Path) -> None:
    srt = _srt(tmp_path / "f.SRT", 4)
    out = tmp_path / "f.csv"
    result = _command(srt, "--out", out)  # as users run it; in-process below
    assert result.returncode == 0, result.stderr
    table = pd.read_csv(out)
    assert tuple(table.columns) == TELEMETRY_COLUMNS and len(table) == 4
    assert table["latitude"][1] == pytest.approx(45.00001) and table["location_valid"].all()
    assert table["frame_quat_w"].isna().all()
    video = _parrot_video(tmp_path / "p.mp4", n=5)
    assert telemetry_cli.main([str(video), "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert len(table) == 5 and table["hfov_deg"][0] == 60.0 and table["frame_quat_w"][0] == 0.5
    record = tmp_path / "record.bin"
    record.write_bytes(OFFICIAL_V3)
    assert telemetry_cli.main([str(record), "--out", str(out), "--format", "parrot-record"]) == 0
    assert pd.read_csv(out)["latitude"][0] == pytest.approx(0.1, abs=1e-6)


@pytest.mark.parametrize(
    ("content", "fmt", "message"),
    [
        (b"\x12\x34\x56\x78" * 4, "parrot-record", r"record\.bin: record 1: "),
        (b"1\n00:00:00,000 --> 00:00:01,000\n[iso: 100]\n\n" * 3, "srt", r"record\.bin: 3 of 3"),
        (b"not a video", "parrot-mp4", r"record\.bin: "),
    ],
)
def test_bad_input_exits_2_naming_the_file_and_the_record(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, fmt: str, message: str
) -> None:
    source = tmp_path / "record.bin"
    source.write_bytes(content)
    status = telemetry_cli.main([str(source), "--out", str(tmp_path / "out.csv"), "--format", fmt])
    err = capsys.readouterr().err
    assert status == 2
    assert "Traceback" not in err
    assert re.search(message, err), err
    assert not (tmp_path / "out.csv").exists()


def test_the_pipeline_checks_every_video_s_telemetry_before_any_work(tmp_path: Path) -> None:
    from rdc.validate import check_video_metadata

    videos = tmp_path / "Input" / "Videos"
    _parrot_video(videos / "parrot.mp4", n=5)
    write_video(videos / "dji.mp4", n_frames=5)
    _srt(videos / "dji.SRT", 5)
    write_video(videos / "plain.mp4", n_frames=5)
    assert check_video_metadata(tmp_path / "Input", (".mp4",)) == 2
    (videos / "dji.SRT").write_text("1\n00:00:00,000 --> 00:00:01,000\n[iso: 100]\n\n" * 2)
    with pytest.raises(RdcError, match=r"dji\.SRT: 2 of 2 cues"):
        check_video_metadata(tmp_path / "Input", (".mp4",))
    # a forced source is the only one checked: a bad SRT does not stop a Parrot-only run
    assert check_video_metadata(tmp_path / "Input", (".mp4",), "parrot") == 1
    assert check_video_metadata(tmp_path / "Input", (".mp4",), "none") == 0
    with pytest.raises(RdcError, match=r"dji\.SRT"):
        check_video_metadata(tmp_path / "Input", (".mp4",), "srt")


def test_an_srt_without_any_position_gives_a_video_without_positions(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    forms = PROJECT_ROOT / "tests" / "data" / "dji_srt_forms"
    video = write_video(tmp_path / "indoor.mp4", n_frames=4, fps=30)
    (tmp_path / "indoor.SRT").write_bytes((forms / "mavic_air_no_position.SRT").read_bytes())
    with caplog.at_level(logging.WARNING):
        found = read_telemetry(probe_video(video), system=SYSTEM)
    assert found.kind == "srt" and found.frames_with_position == 0
    assert not found.table["location_valid"].any() and found.table["indoor"].all()
    assert np.isnan(found.table[["x", "y", "z"]].to_numpy(dtype=float)).all()
    said = [r.getMessage() for r in caplog.records if "gives a position" in r.getMessage()]
    assert said == [
        f"{tmp_path / 'indoor.SRT'}: none of its 4 cues gives a position: indoor.mp4 goes on "
        "as a video without positions (frames sampled evenly in time, no position prior; "
        "orientations and intrinsics from the telemetry where it gives them)"
    ]


def test_parrot_records_are_placed_by_their_frame_timestamps(tmp_path: Path) -> None:
    """The records of frames 5.. are one frame late on the track: their frame timestamps
    (libvideo-metadata's timestamp extension) put them back on their frames."""
    n = 12
    times = {}
    for stamped in (True, False):
        video = write_video(tmp_path / f"late_{stamped}.mp4", n_frames=n, fps=10)
        frames = frame_times_s(video)
        samples = [
            encode_v3(
                latitude=48.8 + i * 1e-5,
                longitude=2.3,
                altitude_m=100.0,
                frame_quat=Q,
                timestamp_us=7_000_000 + i * 100_000 if stamped else None,
            )
            for i in range(n)
        ]
        late = frames + np.where(np.arange(n) >= 5, 0.1, 0.0)
        add_metadata_track(video, samples, late, MIME_V3)
        telemetry = read_parrot_track(video)
        assert telemetry is not None
        times[stamped] = telemetry.time_s
        table = read_telemetry(probe_video(video), system=SYSTEM).table
        truth = gps_to_system(
            48.8 + np.arange(n) * 1e-5, np.full(n, 2.3), np.full(n, 100.0), SYSTEM
        )
        on_their_frames = np.isclose(table["y"], truth[:, 1], rtol=0, atol=0.05)
        if stamped:
            assert on_their_frames.all()
        else:  # by the samples' times: record 5 lands on frame 6, frame 5 has none
            assert not on_their_frames[5:].any() and on_their_frames[:5].all()
    np.testing.assert_allclose(times[True], frames, atol=1e-6)
    np.testing.assert_allclose(times[False], late, atol=1e-6)


def test_a_parrot_record_file_gives_its_frame_timestamp(tmp_path: Path) -> None:
    record = tmp_path / "record.bin"
    record.write_bytes(OFFICIAL_V3)  # frame_timestamp 42000000 us
    out = tmp_path / "record.csv"
    assert telemetry_cli.main([str(record), "--out", str(out), "--format", "parrot-record"]) == 0
    assert pd.read_csv(out)["time_s"].tolist() == [42.0]
    record.write_bytes(encode_v3(latitude=1.0, longitude=2.0, altitude_m=3.0, frame_quat=Q))
    assert telemetry_cli.main([str(record), "--out", str(out), "--format", "parrot-record"]) == 0
    assert pd.read_csv(out)["time_s"].tolist() == [0.0]  # no timestamp: 0
