"""DJI SRT sidecars: real files of several generations (`tests/data/real/telemetry/dji`)
and hand-written ones for the edge cases."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rdc.errors import RdcError
from rdc.media.telemetry.dji_srt import (
    FORM_BRACKETS,
    FORM_HOME_GPS,
    FORM_LAT_GPS,
    FORM_ONE_LINE,
    read_srt,
    srt_for,
)

# file, form, cues, first latitude and longitude (tests/data/real/README.md)
REAL_FILES = [
    ("mavic_pro.SRT", FORM_HOME_GPS, 468, -20.2533, 149.0251),
    ("broken_incomplete.SRT", FORM_HOME_GPS, 19, -34.7383, -58.4563),
    ("p4p_sample.SRT", FORM_ONE_LINE, 5, 47.4692, 8.2090),
    ("p4_rtk.SRT", FORM_ONE_LINE, 55, -34.237922, -58.851745),
    ("mavic_2pro_new.SRT", FORM_BRACKETS, 8952, -35.080155, -60.286702),
    ("air2s.srt", FORM_BRACKETS, 17, 41.424724, 2.234156),
    ("Avata360_clip.SRT", FORM_BRACKETS, 5, 53.365080, 6.460739),
]


@pytest.mark.parametrize(("name", "form", "cues", "lat", "lon"), REAL_FILES)
def test_real_files_give_one_row_per_cue_and_their_first_position(
    real_data_dir: Path, name: str, form: str, cues: int, lat: float, lon: float
) -> None:
    srt = read_srt(real_data_dir / "telemetry" / "dji" / name)
    assert srt.form == form
    assert len(srt) == cues
    assert srt.number.tolist() == list(range(1, cues + 1))
    assert (srt.latitude[0], srt.longitude[0]) == pytest.approx((lat, lon), abs=1e-9)
    assert srt.location_valid.all()
    assert np.all(np.diff(srt.start_s) > 0)


def test_the_cut_file_gives_its_complete_cues(
    real_data_dir: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING):
        srt = read_srt(real_data_dir / "telemetry" / "dji" / "broken_incomplete.SRT")
    assert len(srt) == 19 and srt.number[-1] == 19
    assert "cue 20 is cut" in caplog.text
    assert srt.altitude_reference == "take-off"
    assert srt.altitude_m[:3] == pytest.approx([20.1, 20.2, 20.2])


def test_real_fields_gimbal_focal_and_altitudes(real_data_dir: Path) -> None:
    folder = real_data_dir / "telemetry" / "dji"
    rtk = read_srt(folder / "p4_rtk.SRT")
    assert rtk.gimbal_deg[0] == pytest.approx([110.4, -24.4, 0.0])  # yaw, pitch, roll
    assert rtk.drone_deg[0] == pytest.approx([110.1, 2.7, -7.0])
    assert rtk.altitude_reference == "absolute"  # HOME's altitude + H
    assert rtk.altitude_m[0] == pytest.approx(-57.98 + 85.80)
    avata = read_srt(folder / "Avata360_clip.SRT")
    assert avata.gimbal_deg[0] == pytest.approx([-162.8, 0.0, 0.0])
    assert avata.altitude_m[0] == pytest.approx(-124.744)  # abs_alt, sign kept
    assert avata.focal_35mm[0] == pytest.approx(28.0)
    mavic2 = read_srt(folder / "mavic_2pro_new.SRT")
    assert mavic2.focal_35mm[0] == pytest.approx(28.0)  # written x10: 280
    assert mavic2.frame_count[:4].tolist() == [218, 219, 220, 222]
    assert np.isnan(mavic2.altitude_m).all()
    assert mavic2.per_frame and not rtk.per_frame
    assert read_srt(folder / "air2s.srt").altitude_m[0] == pytest.approx(117.0)


def _cue(number: int, start_s: float, payload: str, length_s: float = 1.0) -> str:
    def stamp(t: float) -> str:
        ms = round(t * 1000)
        h, m, s = ms // 3_600_000, ms // 60_000 % 60, ms // 1000 % 60
        return f"{h:02d}:{m:02d}:{s:02d},{ms % 1000:03d}"

    return f"{number}\n{stamp(start_s)} --> {stamp(start_s + length_s)}\n{payload}\n\n"


def test_bom_crlf_multi_line_payloads_no_fix_and_latitude_first(tmp_path: Path) -> None:
    text = "".join(
        _cue(
            k + 1,
            float(k),
            f"HOME(-5.1,40.2) 2020.01.01 10:00:0{k}\nGPS({lat},{lon},12) BAROMETER:{k}.5\n"
            "ISO:100 Shutter:60",
        )
        for k, (lat, lon) in enumerate([(40.1, -120.5), (0, 0), (40.2, -120.6)])
    )
    path = tmp_path / "latitude_first.SRT"
    path.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    srt = read_srt(path)
    assert len(srt) == 3 and srt.form == FORM_HOME_GPS
    assert srt.location_valid.tolist() == [True, False, True]
    assert (srt.latitude[0], srt.longitude[0]) == (40.1, -120.5)  # b beyond 90: a is latitude
    assert np.isnan(srt.latitude[1])
    assert any("latitude comes first" in note for note in srt.notes)
    assert srt.altitude_m.tolist() == [0.5, 1.5, 2.5]


def test_few_bad_cues_are_skipped_with_a_warning_most_refuse_the_file(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    good = "[latitude: 45.000001] [longitude: 6.000002] [rel_alt: 10.0 abs_alt: 300.5]"
    cues = [_cue(k + 1, k / 30, good, 1 / 30) for k in range(10)]
    cues[4] = _cue(5, 4 / 30, "[latitude: garbage] [iso: 100]", 1 / 30)
    cues[6] = _cue(7, 6 / 30, "[latitude: 95.0] [longitude: 6.0]", 1 / 30)
    path = tmp_path / "few.srt"
    path.write_text("".join(cues))
    with caplog.at_level(logging.WARNING):
        srt = read_srt(path)
    assert srt.number.tolist() == [1, 2, 3, 4, 6, 8, 9, 10]
    assert "2 bad cues skipped: 5, 7" in caplog.text and "few.srt" in caplog.text
    assert srt.altitude_m[0] == 300.5 and srt.altitude_reference == "absolute"
    bad = tmp_path / "most.srt"
    bad.write_text("".join(_cue(k + 1, k, "[iso: 100]") for k in range(5)) + cues[0])
    with pytest.raises(RdcError, match=r"most\.srt: 5 of 6 cues .* cue 1"):
        read_srt(bad)
    empty = tmp_path / "empty.srt"
    empty.write_text("nothing here\n")
    with pytest.raises(RdcError, match="no subtitle cue"):
        read_srt(empty)


def test_focal_length_zoom_and_sidecar_names(tmp_path: Path) -> None:
    payload = (
        "[focal_len: 240] [dzoom_ratio: 20000, delta:0] [latitude: 1.5] [longitude: 2.5] "
        "[Drone: Yaw:12.5, Pitch:-3.0, Roll:1.0] [gb_yaw: 10.0 gb_pitch: -90.0 gb_roll: 0.0]"
    )
    path = tmp_path / "clip.SRT"
    path.write_text(_cue(1, 0.0, payload, 0.04) + _cue(2, 0.04, payload, 0.04))
    srt = read_srt(path)
    assert srt.focal_35mm.tolist() == [48.0, 48.0]  # 24 mm x 2 (a ratio written x10000)
    assert srt.drone_deg[0].tolist() == [12.5, -3.0, 1.0]
    assert srt.gimbal_deg[0].tolist() == [10.0, -90.0, 0.0]
    video = tmp_path / "clip.mp4"
    assert srt_for(video) == path
    assert srt_for(tmp_path / "other.mp4") is None


# The forms rdc refused before (issue 38): a few cues each, built around lines verbatim from
# real files (tests/data/dji_srt_forms/README.md): file, forms per cue, cues, location_valid,
# first latitude and longitude (None: no fix in the file)
FORMS_DIR = Path(__file__).resolve().parents[1] / "data" / "dji_srt_forms"
ISSUE_FORMS = [
    ("matrice_300.SRT", [FORM_LAT_GPS] * 5, [1] * 5, (36.6146, -6.1120)),
    ("mavic_air_no_position.SRT", [FORM_BRACKETS] * 4, [0] * 4, None),
    ("no_fix_cues.SRT", [FORM_HOME_GPS] * 6, [0, 0, 0, 1, 1, 1], (40.4168, -3.7038)),
    ("form_change.SRT", [FORM_ONE_LINE] + [FORM_BRACKETS] * 4, [1] * 5, (-34.6502, -59.409424)),
]


@pytest.mark.parametrize(("name", "forms", "valid", "first_fix"), ISSUE_FORMS)
def test_every_form_gives_one_row_per_cue_with_its_first_fix(
    tmp_path: Path, name: str, forms: list[str], valid: list[int], first_fix: tuple | None
) -> None:
    srt = read_srt(FORMS_DIR / name)
    assert srt.cue_form == forms
    assert srt.number.tolist() == list(range(1, len(forms) + 1))
    assert srt.location_valid.astype(int).tolist() == valid
    assert np.isnan(srt.latitude[~srt.location_valid]).all()
    if first_fix is not None:
        k = valid.index(1)
        assert (srt.latitude[k], srt.longitude[k]) == pytest.approx(first_fix, abs=1e-9)
    out = tmp_path / "out.csv"  # the user's command: one row per cue, exit 0
    from rdc.cli import telemetry as telemetry_cli

    assert telemetry_cli.main([str(FORMS_DIR / name), "--out", str(out), "--format", "srt"]) == 0
    table = pd.read_csv(out)
    assert table["record"].tolist() == srt.number.tolist()
    assert table["location_valid"].tolist() == valid


def test_the_forms_fields_units_and_order(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO):
        m300 = read_srt(FORMS_DIR / "matrice_300.SRT")  # CRLF, latitude first, units glued
    assert m300.form == FORM_LAT_GPS and not m300.per_frame
    assert m300.altitude_m.tolist() == [0.3, 0.3, 0.8, 1.3, 4.1]  # BAROMETER:..M
    assert m300.altitude_reference == "take-off"
    assert "latitude first" in caplog.text
    lost = read_srt(FORMS_DIR / "no_fix_cues.SRT")
    assert lost.altitude_m.tolist() == [0.0, 0.0, 0.0, 0.1, 1.2, 3.4]
    assert any("3 cues without a fix" in note for note in lost.notes)
    changed = read_srt(FORMS_DIR / "form_change.SRT")
    assert changed.form == f"{FORM_ONE_LINE} (1 cue), then {FORM_BRACKETS} (4 cues)"
    assert changed.gimbal_deg[0] == pytest.approx([-76.0, -27.3, 0.0])  # G.PRY with degrees
    assert changed.drone_deg[0] == pytest.approx([-76.2, -2.1, 0.4])
    assert changed.altitude_m.tolist() == pytest.approx([21.34 + 12.30, 33.74, 33.84, 33.94, 34.04])
    assert changed.altitude_reference == "absolute"
    assert np.isnan(changed.focal_35mm[0]) and changed.focal_35mm[1] == 24.0
    assert changed.frame_count.tolist() == [-1, 2, 3, 4, 5]


def test_feet_metres_and_n_a_in_any_form(tmp_path: Path) -> None:
    payloads = [
        "2022.06.21 16:06:17\nGPS(36.6146,-6.1120,0.0M) BAROMETER:32.8ft",
        "GPS(39.906217,116.391305,69.800) BAROMETER(91.2) HOME(39.906206,116.391400)",
        "F/2.8, SS 100, ISO 100, EV 0, GPS (8.2090, 47.4692, 18), D 0.00m, H 100.0ft, "
        "H.S 0.00m/s, V.S 0.00m/s",
        "FrameCnt : 4\n[iso : 100] [shutter : 1/50.0] [latitude: N/A] [longitude: N/A] "
        "[rel_alt: 10.0 m abs_alt: 328.0 ft]",
    ]
    path = tmp_path / "units.SRT"
    path.write_text("".join(_cue(k + 1, float(k), p) for k, p in enumerate(payloads)))
    srt = read_srt(path)
    assert srt.cue_form == [FORM_LAT_GPS, FORM_LAT_GPS, FORM_ONE_LINE, FORM_BRACKETS]
    assert srt.altitude_m.tolist() == pytest.approx([32.8 * 0.3048, 91.2, 30.48, 328 * 0.3048])
    assert srt.latitude[:3].tolist() == [36.6146, 39.906217, 47.4692]  # Avata 2: latitude first
    assert srt.longitude[:3].tolist() == [-6.1120, 116.391305, 8.2090]
    assert srt.location_valid.tolist() == [True, True, True, False]


def test_a_cut_or_garbled_cue_is_still_skipped_by_number(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    good = [
        f"2022.06.21 16:06:{17 + k:02d}\nGPS(36.61{k},-6.1120,0.0M) BAROMETER:0.3M"
        for k in range(6)
    ]
    good[2] = "2022.06.21 16:06:19\nGPS(36.6"  # its position cut
    good[4] = '<font size="36">FrameCnt : 5, DiffTime : 33ms'  # neither position nor camera
    path = tmp_path / "garbled.SRT"
    path.write_text("".join(_cue(k + 1, float(k), p) for k, p in enumerate(good)))
    with caplog.at_level(logging.WARNING):
        srt = read_srt(path)
    assert srt.number.tolist() == [1, 2, 4, 6]
    assert "2 bad cues skipped: 3, 5 (its position does not parse)" in caplog.text
