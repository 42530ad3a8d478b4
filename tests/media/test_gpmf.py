"""GoPro's GPMF telemetry: the real Karma video read as ExifTool reads it, GPS5 payloads our
writer makes read back (SCAL, TSMP, fix), a drone's clock mapped onto the track's, bad
payloads, the source chosen by `--metadata_source auto`, and the CSV command."""

from __future__ import annotations

import logging
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rdc.cli import telemetry as telemetry_cli
from rdc.errors import RdcError
from rdc.media.probe import probe_video
from rdc.media.telemetry.gpmf import decode_payload, sample_times, type_fields
from rdc.media.telemetry.mp4 import read_movie
from rdc.media.telemetry.sources import gopro_track, read_gopro_track, read_telemetry
from rdc.synthetic.gpmf_writer import add_gpmf_track, gps5_payloads, nest, numbers, text
from rdc.validate import check_video_metadata
from tests.media.helpers import write_video

EXIFTOOL = shutil.which("exiftool")
#: ExifTool 12.57's `exiftool -ee -n karma.mp4`: the first fix, and how many there are.
KARMA_FIRST_FIX = (33.1253688, -117.3310668, 15.711)
KARMA_FIXES = 47
SYSTEM = "epsg:32611"  # UTM 11N: California


@pytest.fixture(scope="module")
def karma(real_data_dir: Path) -> Path:
    return real_data_dir / "telemetry" / "gopro" / "karma.mp4"


def _exiftool_fixes(path: Path) -> np.ndarray:
    """`(N, 3)` latitude, longitude, altitude of every embedded GPS fix, as ExifTool reads
    them (its lines are grouped by tag, each tag's in the file's order)."""
    assert EXIFTOOL is not None
    out = subprocess.run(
        [EXIFTOOL, "-ee", "-n", "-a", "-s", "-GPSLatitude", "-GPSLongitude", "-GPSAltitude", path],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    tags: dict[str, list[float]] = {}
    for line in out.splitlines():
        match = re.match(r"\s*(GPS\w+)\s*:\s*(\S+)", line)
        if match:
            tags.setdefault(match.group(1), []).append(float(match.group(2)))
    return np.column_stack([tags["GPSLatitude"], tags["GPSLongitude"], tags["GPSAltitude"]])


# --------------------------------------------------------------------------- the Karma


def test_karma_gives_exiftools_47_fixes_in_time_order_with_the_aircrafts_attitude(
    karma: Path,
) -> None:
    telemetry = read_gopro_track(karma)
    assert telemetry is not None and telemetry.source == "gopro"
    assert len(telemetry) == KARMA_FIXES and telemetry.location_valid.all()
    first = (telemetry.latitude[0], telemetry.longitude[0], telemetry.altitude_m[0])
    assert first == pytest.approx(KARMA_FIRST_FIX, abs=1e-9)
    assert "GLPI positions of GoPro Karma v1.0" in telemetry.description
    # On the video's timeline (12.08 s), 4 records a second, in order.
    times = telemetry.time_s
    assert np.all(np.diff(times) > 0) and 0 < times[0] < 0.5 and 11.5 < times[-1] < 12.08
    assert np.median(np.diff(times)) == pytest.approx(0.2566, abs=0.002)
    # GLPI's speed north, east, down; ATTD: yaw (heading 331.6 degrees), the nose down.
    assert telemetry.speed_ned[0] == pytest.approx((0.88, -0.75, -0.08))
    assert telemetry.drone_deg is not None
    yaw, pitch, roll = telemetry.drone_deg[0]
    assert (yaw, pitch, roll) == pytest.approx((-28.44, -10.33, -4.43), abs=0.01)
    # Not the camera's: the camera hangs on the Karma's gimbal, whose angles are not there.
    assert np.isnan(telemetry.quat).all()


@pytest.mark.skipif(EXIFTOOL is None, reason="exiftool is not installed (libimage-exiftool-perl)")
def test_karma_fixes_are_exiftools_one_by_one(karma: Path) -> None:
    theirs = _exiftool_fixes(karma)
    telemetry = read_gopro_track(karma)
    assert telemetry is not None
    ours = np.column_stack([telemetry.latitude, telemetry.longitude, telemetry.altitude_m])
    assert ours.shape == theirs.shape == (KARMA_FIXES, 3)
    np.testing.assert_allclose(ours, theirs, atol=1e-7)


def test_auto_takes_the_gpmf_track_and_the_command_writes_its_rows(
    karma: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    info = probe_video(karma)
    found = read_telemetry(info, system=SYSTEM)
    assert found.kind == "gopro" and found.intrinsics == "guess"
    valid = found.table["location_valid"].to_numpy(dtype=bool)
    # 4 Hz records interpolated on the 362 frames between the first and the last record.
    assert 300 < valid.sum() < len(valid) == 362
    assert found.frames_with_orientation == 0
    assert "GoPro GPMF track" in found.summary(karma)
    forced = read_telemetry(info, source="gopro", system=SYSTEM)
    assert forced.frames_with_position == found.frames_with_position
    out = tmp_path / "karma.csv"
    assert telemetry_cli.main([str(karma), "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert len(table) == KARMA_FIXES and table["location_valid"].all()
    assert table.loc[0, ["latitude", "longitude", "altitude_m"]].tolist() == pytest.approx(
        KARMA_FIRST_FIX
    )
    assert table["drone_yaw_deg"].notna().all() and table["frame_quat_w"].isna().all()
    assert "47 rows, 47 with a position, 0 with an orientation" in capsys.readouterr().out


def test_positions_far_outside_the_system_are_said_with_the_scale_error(
    karma: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """California in Lambert-93 (the default --system): distances 2.49 % long, which the
    georegistration would take as the model's scale."""
    info = probe_video(karma)
    with caplog.at_level(logging.WARNING):
        read_telemetry(info, system="epsg:2154")
    assert "far outside the area of use of --system EPSG:2154" in caplog.text
    assert "+2.49 % off" in caplog.text and "EPSG:32611" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        read_telemetry(info, system=SYSTEM)
    assert "area of use" not in caplog.text


# --------------------------------------------------------------------------- written by us


def _gopro_video(tmp_path: Path, times: np.ndarray, fix: list[int] | None = None) -> Path:
    video = write_video(tmp_path / "GH010001.MP4", n_frames=40, fps=10)
    lat = 45.0 + 1e-5 * np.arange(len(times))
    lon = 5.0 - 2e-5 * np.arange(len(times))
    alt = 300.0 + 0.25 * np.arange(len(times))
    payloads, starts = gps5_payloads(times, lat, lon, alt, fix=fix)
    add_gpmf_track(video, payloads, starts)
    return video


def test_gps5_written_with_scal_and_tsmp_reads_back_at_its_times(tmp_path: Path) -> None:
    times = np.arange(0, 4.0, 1 / 18)  # 18 Hz, as GoPro cameras record GPS
    video = _gopro_video(tmp_path, times)
    movie = read_movie(video)
    track = gopro_track(movie)
    assert track is not None and track.handler == "meta" and track.n_samples == 4
    telemetry = read_gopro_track(video, movie)
    assert telemetry is not None and len(telemetry) == len(times)
    assert "GPS5 positions of Camera" in telemetry.description
    k = np.arange(len(times))
    np.testing.assert_allclose(telemetry.latitude, 45.0 + 1e-5 * k, atol=1e-7)  # SCAL 1e7
    np.testing.assert_allclose(telemetry.longitude, 5.0 - 2e-5 * k, atol=1e-7)
    np.testing.assert_allclose(telemetry.altitude_m, 300.0 + 0.25 * k, atol=1e-3)  # SCAL 1000
    # TSMP: the 72 samples at the stream's own rate over the 4 payloads of 1 s.
    np.testing.assert_allclose(telemetry.time_s, times, atol=0.03)
    # The video: 40 frames at 10 fps, placed between the 18 Hz samples.
    found = read_telemetry(probe_video(video), system="epsg:2154")
    assert found.kind == "gopro" and found.frames_with_position == 40


def test_payloads_without_a_gps_lock_give_rows_without_a_position(tmp_path: Path) -> None:
    times = np.arange(0, 3.0, 0.1)
    video = _gopro_video(tmp_path, times, fix=[3, 0, 3])
    telemetry = read_gopro_track(video)
    assert telemetry is not None and len(telemetry) == 30
    locked = telemetry.location_valid
    assert locked[:10].all() and not locked[10:20].any() and locked[20:].all()
    assert np.isnan(telemetry.latitude[10:20]).all()


def test_a_camera_without_gps_has_no_gopro_telemetry(tmp_path: Path) -> None:
    video = write_video(tmp_path / "GH010002.MP4", n_frames=20, fps=10)
    samples = numbers("ACCL", "s", [[4100, 0, -10], [4101, 1, -11]])
    accl = nest("STRM", [numbers("TSMP", "L", [[2]]), numbers("SCAL", "s", [[418]]), samples])
    payload = nest("DEVC", [text("DVNM", "Camera"), accl])
    add_gpmf_track(video, [payload, payload], [0.0, 1.0])
    assert read_gopro_track(video) is None
    found = read_telemetry(probe_video(video), system="epsg:2154")
    assert found.kind == "none"
    streams = decode_payload(payload)
    np.testing.assert_allclose(streams[0].values["ACCL"][0], np.array([4100, 0, -10]) / 418)


def test_a_drones_records_are_mapped_from_its_clock_onto_the_track(tmp_path: Path) -> None:
    """GLPI-like records (TYPE `LllllsssS`, a SCAL per field, the time on the drone's
    clock, which runs 1 % slow and started 100 s earlier), 4 a second."""
    scale = (1000, 1e7, 1e7, 1000, 1000, 100, 100, 100, 100)
    true_t = np.arange(0.1, 4.0, 0.25)
    boot = 100.0 + true_t / 1.01
    rows = np.column_stack(
        [boot, np.full(len(boot), 48.5), np.full(len(boot), 2.25), np.full(len(boot), 150.0)]
        + [np.full(len(boot), v) for v in (20.0, 1.5, -0.5, 0.1, 90.0)]
    )
    payloads = []
    for start in range(4):
        inside = (true_t >= start) & (true_t < start + 1)
        stream = [
            numbers("TSMP", "L", [[int(inside.sum())]]),
            text("STNM", "Position"),
            text("TYPE", "LllllsssS"),
            numbers("SCAL", "l", [[s] for s in scale]),
            numbers("GLPI", "LllllsssS", rows[inside] * np.array(scale)),
        ]
        payloads.append(nest("DEVC", [text("DVNM", "Drone"), nest("STRM", stream)]))
    video = write_video(tmp_path / "karma_like.mp4", n_frames=40, fps=10)
    add_gpmf_track(video, payloads, np.arange(4.0))
    telemetry = read_gopro_track(video)
    assert telemetry is not None and len(telemetry) == len(true_t)
    assert telemetry.latitude == pytest.approx(np.full(len(true_t), 48.5))
    assert telemetry.speed_ned[0] == pytest.approx((1.5, -0.5, 0.1))
    # Each record lands in its payload: within the slack the payload boundaries leave.
    np.testing.assert_allclose(telemetry.time_s, true_t, atol=0.1)
    assert any("clock mapped" in note for note in telemetry.notes)


def test_bad_payloads_are_skipped_and_named_and_too_many_stop(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    times = np.arange(0, 4.0, 0.1)
    payloads, starts = gps5_payloads(times, np.full(40, 45.0), np.full(40, 5.0), np.full(40, 9.0))
    claim = struct.pack(">H", len(payloads[1]))  # DEVC claims 8 bytes more than there are
    cut = payloads[1][:6] + claim + payloads[1][8:]
    one_bad = write_video(tmp_path / "one.mp4", n_frames=40, fps=10)
    add_gpmf_track(one_bad, [payloads[0], cut, payloads[2], payloads[3]], starts)
    with caplog.at_level(logging.WARNING):
        telemetry = read_gopro_track(one_bad)
    assert telemetry is not None and len(telemetry) == 30
    assert "1 bad payload skipped: payload 2" in caplog.text
    many_bad = write_video(tmp_path / "many.mp4", n_frames=40, fps=10)
    add_gpmf_track(many_bad, [payloads[0], cut, cut, cut], starts)
    with pytest.raises(RdcError, match=r"3 of 4 GPMF payloads do not decode \(first: payload 2"):
        read_gopro_track(many_bad)
    # The check before any work (`rdc.validate`) stops there too.
    videos = tmp_path / "Input" / "Videos"
    videos.mkdir(parents=True)
    many_bad.rename(videos / many_bad.name)
    with pytest.raises(RdcError, match="GPMF payloads do not decode"):
        check_video_metadata(tmp_path / "Input", (".mp4",))


def test_type_strings_and_sample_times() -> None:
    assert type_fields("f[3]Ls") == ["f", "f", "f", "L", "s"]
    assert type_fields("LllllsssS\0") == list("LllllsssS")
    starts, durations = np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 1.0])
    # Without TSMP, each payload's samples spread evenly over it.
    even = sample_times(starts, durations, [2, 4, 2], [None, None, None], [None] * 3)
    assert even.tolist() == [0.0, 0.5, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5]
    # A sensor at 18.3 Hz (its clock, not the camera's) in payloads of 1 s: 18 or 19
    # samples each. With TSMP, within half a sample interval of their times (where a
    # payload's boundary falls between two samples is not known).
    true = np.arange(0.02, 10.0, 1 / 18.3)
    counts = np.histogram(true, bins=np.arange(11.0))[0]
    assert set(counts) == {18, 19}
    starts, durations = np.arange(10.0), np.ones(10)
    fitted = sample_times(starts, durations, counts, list(np.cumsum(counts)), [None] * 10)
    assert np.abs(fitted - true).max() < 0.5 / 18.3
    spread = sample_times(starts, durations, counts, [None] * 10, [None] * 10)
    assert np.abs(spread - true).max() > 0.9 / 18.3
