"""Parrot metadata records: libvideo-metadata's own v3 test record, hand-built v1, v2 and
protobuf records, "no fix", negative altitudes, bad records, session metadata."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from rdc.media.telemetry.parrot import (
    MIME_PROTO,
    MIME_V1,
    MIME_V3,
    RecordError,
    decode_record,
    decode_records,
    parse_iso6709,
    session_metadata,
)
from rdc.synthetic.parrot_writer import encode_v3

# The packed v3 record of libvideo-metadata's `tests/vmeta_test_v3.c` (`packed_meta`): the
# base, a timestamp, an automation, a thermal and a LFIC extension, as the library writes
# the test's documented values (below).
OFFICIAL_V3 = bytes.fromhex(
    "503300290000199900066666000ccccc01a4000f2a002a6b"
    "006b00330baf175e230d2ebd0baf175e230d2ebd0baf175e"
    "230d2ebd004c00042000266600b300cc000009030a0b0304"
    "45310002000000000280de804533000700066666000ccccc"
    "01a4000000066666000ccccc01a400000a01000045340005"
    "000300060009000300060009000300060009010745360006"
    "13332ccc00066666000ccccc01a40000002a199900016b85"
)


# A v3 record laid out field by field as libvideo-metadata's `vmeta_frame_v3_write` and
# `vmeta_frame_ext_timestamp_write` write it (big-endian): the 72-byte base, then the
# timestamp extension; each value chosen exact in its fixed-point field.
DOCUMENTED_V3 = bytes.fromhex(
    "5033"  # identifier 0x5033 ("P3")
    "0014"  # 20 words (80 bytes) after this header: the base's 68 and the extension's 12
    "00018000"  # ground distance 1.5 m (i32 / 2^16)
    "0b600000"  # latitude 45.5 (i32 / 2^22)
    "ffb00000"  # longitude -1.25 (i32 / 2^22)
    "00788009"  # altitude 120.5 m (upper 24 bits, / 2^8), 9 satellites (low byte)
    "0280ff0000800300"  # speed north 2.5, east -1, down 0.5, air 3 m/s (i16 / 2^8 each)
    "4000000000000000"  # drone quaternion w, x, y, z: (1, 0, 0, 0) (i16 / 2^14 each)
    "2000200020002000"  # frame base quaternion (0.5, 0.5, 0.5, 0.5)
    "2000e0002000e000"  # frame quaternion (0.5, -0.5, 0.5, -0.5)
    "0200"  # exposure 2 ms (u16 / 2^8)
    "0064"  # gain 100
    "60008000"  # AWB red 1.5, blue 2 (u16 / 2^14 each)
    "45002b80"  # fields of view 69, 43.5 degrees (u16 / 2^8 each)
    "0003e804"  # link goodput 1000 kbit/s (upper 24 bits), quality 4 (low byte)
    "d8570300"  # RSSI -40 dBm, battery 87 %, state 3 (flying), mode 0 (manual) (a byte each)
    "4531"  # extension identifier 0x4531: timestamp
    "0002"  # 2 words after its header
    "0000000000bebc20"  # frame timestamp 12,500,000 us (u64)
)


def test_a_v3_record_laid_out_from_the_documentation() -> None:
    assert len(DOCUMENTED_V3) == 84
    r = decode_record(DOCUMENTED_V3, MIME_V3)
    assert (r.kind, r.timestamp_us, r.sv_count) == ("v3", 12_500_000, 9)
    assert (r.latitude, r.longitude, r.altitude_m) == (45.5, -1.25, 120.5)
    assert (r.ground_distance_m, r.speed, r.air_speed) == (1.5, (2.5, -1.0, 0.5), 3.0)
    assert (r.drone_quat, r.frame_base_quat) == ((1, 0, 0, 0), (0.5, 0.5, 0.5, 0.5))
    assert r.frame_quat == (0.5, -0.5, 0.5, -0.5)
    assert (r.exposure_ms, r.gain, r.awb_gains, r.hfov_deg, r.vfov_deg) == (
        2.0,
        100,
        (1.5, 2.0),
        69.0,
        43.5,
    )
    assert (r.link_goodput, r.link_quality, r.wifi_rssi, r.battery_percentage) == (1000, 4, -40, 87)
    assert (r.state, r.mode, r.animation) == (3, 0, 0)
    # the writer's record: the same length, location and timestamp extension, byte for byte
    written = encode_v3(
        latitude=45.5,
        longitude=-1.25,
        altitude_m=120.5,
        frame_quat=(0.5, -0.5, 0.5, -0.5),
        sv_count=9,
        timestamp_us=12_500_000,
    )
    assert written[:4] == DOCUMENTED_V3[:4] and written[8:20] == DOCUMENTED_V3[8:20]
    assert written[-12:] == DOCUMENTED_V3[-12:]
    assert decode_record(written).timestamp_us == 12_500_000
    many = decode_records(
        np.frombuffer(DOCUMENTED_V3 + OFFICIAL_V3, dtype=np.uint8),
        np.array([0, 84]),
        np.array([84, len(OFFICIAL_V3)]),
        MIME_V3,
    )
    assert many.timestamp_us.tolist() == [12_500_000, 42_000_000]


def _unit(*q: float) -> tuple[float, ...]:
    norm = math.sqrt(sum(c * c for c in q))
    return tuple(c / norm for c in q)


def test_the_official_v3_record_decodes_to_its_documented_values() -> None:
    assert len(OFFICIAL_V3) == 168
    r = decode_record(OFFICIAL_V3, "application/octet-stream;type=com.parrot.videometadata3")
    fine = 2.0**-14  # the quaternions' resolution
    assert r.kind == "v3"
    for q in (r.drone_quat, r.frame_base_quat, r.frame_quat):
        assert q == pytest.approx(_unit(0.1, 0.2, 0.3, 0.4), abs=fine)
    assert r.location_valid
    assert r.latitude == pytest.approx(0.1, abs=2.0**-22)
    assert r.longitude == pytest.approx(0.2, abs=2.0**-22)
    assert r.altitude_m == pytest.approx(420.0, abs=2.0**-8)
    assert r.sv_count == 15
    assert r.ground_distance_m == pytest.approx(0.1, abs=2.0**-16)
    assert r.speed == pytest.approx((42.0, 42.42, 0.42), abs=2.0**-8)
    assert r.air_speed == pytest.approx(0.2, abs=2.0**-8)
    assert r.exposure_ms == pytest.approx(0.3, abs=2.0**-8)
    assert r.gain == 4
    assert r.awb_gains == pytest.approx((0.5, 0.6), abs=2.0**-14)
    assert (r.hfov_deg, r.vfov_deg) == pytest.approx((0.7, 0.8), abs=2.0**-8)
    assert (r.link_goodput, r.link_quality, r.wifi_rssi, r.battery_percentage) == (9, 3, 10, 11)
    assert (r.animation, r.state, r.mode) == (0, 3, 4)  # FLYING, MAGIC_CARPET
    assert r.timestamp_us == 42_000_000
    automation = r.extensions["automation"]
    for target in (automation["framing_target"], automation["flight_destination"]):
        assert target["valid"]
        assert (target["latitude"], target["longitude"]) == pytest.approx((0.1, 0.2), abs=1e-6)
        assert target["altitude_m"] == pytest.approx(420.0)
    assert automation["followme_enabled"] == 1 and automation["lookatme_enabled"] == 0
    assert automation["animation"] == 10  # FLIP_FRONT
    thermal = r.extensions["thermal"]
    assert thermal["calib_state"] == 1  # REQUESTED
    for spot in ("min", "max", "probe"):
        s = thermal[spot]
        assert (s["x"], s["y"], s["temp"]) == pytest.approx((0.1, 0.2, 0.3), abs=2.0**-5)
        assert s["valid"] == 1
    lfic = r.extensions["lfic"]
    assert (lfic["target_x"], lfic["target_y"]) == pytest.approx((0.3, 0.7), abs=2.0**-14)
    assert lfic["estimated_precision_m"] == pytest.approx(42.1, abs=2.0**-16)
    assert lfic["grid_precision_m"] == pytest.approx(1.42, abs=2.0**-16)


def test_v3_round_trip_no_fix_and_negative_altitudes() -> None:
    q = _unit(0.6, -0.2, 0.7, 0.3)
    raw = encode_v3(
        latitude=48.8566,
        longitude=-2.3522,
        altitude_m=-35.25,
        frame_quat=q,  # type: ignore[arg-type]
        hfov_deg=69.0,
        vfov_deg=43.5,
        timestamp_us=123_456,
    )
    r = decode_record(raw)
    assert r.location_valid and r.altitude_m == -35.25
    assert (r.latitude, r.longitude) == pytest.approx((48.8566, -2.3522), abs=2.0**-23)
    assert r.frame_quat == pytest.approx(q, abs=2.0**-15)
    assert (r.hfov_deg, r.vfov_deg, r.timestamp_us) == (69.0, 43.5, 123_456)
    lost = decode_record(encode_v3(latitude=None, longitude=None, altitude_m=0.0, frame_quat=q))  # type: ignore[arg-type]
    assert not lost.location_valid
    assert math.isnan(lost.latitude) and math.isnan(lost.altitude_m)


def test_v2_and_v1_records() -> None:
    base = struct.pack(
        ">HHiiii4h4h4hhhhHBBbB",
        0x5032,
        18,  # 32-bit words after the header: the base's 13 and the extensions' 5
        3 << 16,
        round(45.5 * 2**22),
        round(6.25 * 2**22),
        ((round(-12.5 * 256) << 8) & 0xFFFFFF00) - (1 << 32) | 9,
        256,
        -512,
        0,
        0,
        *(round(c * 2**14) for c in (1.0, 0.0, 0.0, 0.0)),
        *(round(c * 2**14) for c in (0.5, 0.5, 0.5, 0.5)),
        0,
        0,
        256,
        100,
        0x83,
        0x01,
        -50,
        77,
    )
    raw = base + struct.pack(">HHQ", 0x4531, 2, 99) + struct.pack(">HHI", 0x4599, 1, 0)
    r = decode_record(raw)
    assert r.kind == "v2" and r.location_valid and r.sv_count == 9
    assert (r.latitude, r.longitude, r.altitude_m) == (45.5, 6.25, -12.5)
    assert r.frame_quat == (0.5, 0.5, 0.5, 0.5) and r.speed == (1.0, -2.0, 0.0)
    assert (r.binning, r.state, r.mode, r.wifi_rssi, r.battery_percentage) == (1, 3, 1, -50, 77)
    assert r.timestamp_us == 99 and "unknown_0x4599" in r.extensions

    v1 = struct.pack(
        ">Q5h4hhHbBiiiiihhhBB",
        5_000_000,
        *(round(a * 4096) for a in (0.5, -0.1, 0.05, 0.0, -1.2)),
        *(round(c * 4096) for c in (0.5, 0.5, 0.5, 0.5)),
        256,
        200,
        -60,
        50,
        500 * 2**20,
        500 * 2**20,
        0,
        10 << 16,
        20 << 16,
        256,
        0,
        0,
        2,
        0,
    )
    r1 = decode_record(v1, MIME_V1)
    assert r1.kind == "v1_recording" and r1.timestamp_us == 5_000_000
    assert not r1.location_valid and r1.altitude_above_takeoff_m == 10.0
    assert r1.frame_quat == (0.5, 0.5, 0.5, 0.5)
    assert r1.drone_euler_rad == pytest.approx((0.5, -0.1, 0.05), abs=2.0**-12)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _field(number: int, wire: int, payload: bytes) -> bytes:
    key = _varint(number << 3 | wire)
    return key + (_varint(len(payload)) + payload if wire == 2 else payload)


def test_a_protobuf_record() -> None:
    quat = b"".join(_field(i + 1, 5, struct.pack("<f", c)) for i, c in enumerate((0.5,) * 4))
    location = (
        _field(1, 1, struct.pack("<d", 43.6))
        + _field(2, 1, struct.pack("<d", 1.44))
        + _field(3, 1, struct.pack("<d", 200.0))
        + _field(7, 1, struct.pack("<d", 150.0))
        + _field(4, 0, _varint(11))
    )
    drone = _field(1, 2, quat) + _field(2, 2, location) + _field(5, 0, _varint(2 * 60))
    camera = (
        _field(1, 0, _varint(7_000_000))
        + _field(3, 2, quat)
        + _field(8, 5, struct.pack("<f", math.radians(68.0)))
        + _field(9, 5, struct.pack("<f", math.radians(40.0)))
    )
    raw = _field(1, 2, drone) + _field(2, 2, camera)
    r = decode_record(raw, MIME_PROTO)
    assert r.kind == "proto" and r.location_valid
    assert (r.latitude, r.longitude, r.altitude_m, r.sv_count) == (43.6, 1.44, 150.0, 11)
    assert r.frame_quat == (0.5, 0.5, 0.5, 0.5) and r.timestamp_us == 7_000_000
    assert (r.hfov_deg, r.vfov_deg) == pytest.approx((68.0, 40.0), abs=1e-4)
    assert r.battery_percentage == 60
    no_location = decode_record(_field(2, 2, camera), MIME_PROTO)
    assert not no_location.location_valid


@pytest.mark.parametrize(
    ("raw", "mime", "message"),
    [
        (b"\x50\x33\x00", None, "too short"),
        (OFFICIAL_V3[:60], None, "at least"),
        (OFFICIAL_V3[:100], None, "claims"),
        (b"\x12\x34" + bytes(70), None, "unknown record identifier 0x1234"),
        (bytes(20), MIME_V1, "v1 recording"),
        (b"\x0a\x05abc", MIME_PROTO, "cut"),
    ],
)
def test_bad_records_raise_a_record_error(raw: bytes, mime: str | None, message: str) -> None:
    with pytest.raises(RecordError, match=message):
        decode_record(raw, mime)


def test_session_metadata_from_meta_keys_udta_atoms_and_the_json_comment() -> None:
    session = session_metadata(
        {
            "com.apple.quicktime.make": "Parrot",
            "com.apple.quicktime.model": "ANAFI",
            "com.parrot.serial": "PI040416AA8H123456",
            "com.parrot.picture.fov": "69.00,43.00",
            "com.parrot.takeoff.loc": "+48.87880000+002.36980000+35.50/",
            "©too": "Lavf60",
        }
    )
    assert session.is_parrot and session.model == "ANAFI"
    assert session.serial_number == "PI040416AA8H123456"
    assert (session.picture_hfov_deg, session.picture_vfov_deg) == (69.0, 43.0)
    assert session.takeoff_location == (48.8788, 2.3698, 35.5)
    older = session_metadata(
        {
            "©mak": "Parrot",
            "©mod": "Bebop 2",
            "©cmt": '{"software_version": "4.0.6", "takeoff_position": "45.1,5.7,210.0", '
            '"picture_hfov": "80.0", "picture_vfov": "49.0"}',
        }
    )
    assert older.model == "Bebop 2" and older.software_version == "4.0.6"
    assert older.takeoff_location == (45.1, 5.7, 210.0)
    assert (older.picture_hfov_deg, older.picture_vfov_deg) == (80.0, 49.0)
    assert parse_iso6709("+500.0+500.0/") is None
    assert not session_metadata({"©too": "Lavf60"}).is_parrot


def test_many_records_at_once_decode_as_one_by_one() -> None:
    cut_extension = OFFICIAL_V3[:-4]  # the LFIC extension claims 4 bytes more than remain
    cut_extension = (
        cut_extension[:2] + struct.pack(">H", (len(cut_extension) - 4) // 4) + (cut_extension[4:])
    )
    samples = [
        OFFICIAL_V3,
        encode_v3(latitude=None, longitude=None, altitude_m=0.0, frame_quat=(1, 0, 0, 0)),
        b"\x12\x34" + bytes(70),
        cut_extension,
        encode_v3(latitude=-33.9, longitude=151.2, altitude_m=-2.0, frame_quat=(0, 1, 0, 0)),
    ]
    buffer = np.frombuffer(b"".join(samples), dtype=np.uint8)
    sizes = np.array([len(s) for s in samples])
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    records = decode_records(buffer, offsets, sizes)
    assert sorted(records.errors) == [2, 3]
    for k in (0, 1, 4):
        one = decode_record(samples[k])
        assert records.location_valid[k] == one.location_valid
        np.testing.assert_array_equal(
            [records.latitude[k], records.longitude[k], records.altitude_m[k]],
            [one.latitude, one.longitude, one.altitude_m],
        )
        assert tuple(records.frame_quat[k]) == one.frame_quat
    assert records.hfov_deg[0] == pytest.approx(0.7, abs=2.0**-8)
    assert np.isnan(records.hfov_deg[4])  # 0: not given
