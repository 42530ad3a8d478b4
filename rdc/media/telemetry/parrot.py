"""Parrot video metadata: the per-frame records of a Parrot MP4's timed-metadata track, and
its untimed session metadata.

Anafi, Bebop 2 and Disco videos carry a track (handler `meta`, sample entry `mett`)
referencing the video track, whose MIME format `application/octet-stream;
type=com.parrot.videometadata<N>` names the record family; each sample is one record.
The layouts are those of Parrot's libvideo-metadata (big-endian; a fixed-point field
`i32/2^22` is a signed 32-bit integer divided by 2^22):

- **v1 recording** (`videometadata1`, 60 bytes, no identifier): frame timestamp (u64 µs),
  drone yaw/pitch/roll and camera pan/tilt (i16/2^12 rad), frame quaternion w, x, y, z
  (i16/2^12), exposure (i16/2^8 ms), gain (u16), RSSI (i8), battery (u8), latitude and
  longitude (i32/2^20 degrees), altitude (upper 24 bits of an i32, /2^8 m) with the
  satellite count in its low byte, altitude above take-off and distance from home
  (i32/2^16 m), speed x, y, z (i16/2^8 m/s), state and mode (u8).
- **v1 streaming** (identifier `0x5031`, 28 bytes basic or 56 extended): the same fields
  without the timestamp (the basic form without location).
- **v2** (`0x5032`): identifier, length in 32-bit words after the 4-byte header, ground
  distance (i32/2^16 m), latitude, longitude (i32/2^22), altitude and satellites (as
  above), speed north, east, down and air speed (i16/2^8), drone and frame quaternions
  (i16/2^14), camera pan/tilt (i16/2^12 rad), exposure (i16/2^8), gain, state (binning in
  bit 7), mode (animation in bit 7), RSSI, battery; then extensions.
- **v3** (`0x5033`): as v2 up to the drone quaternion, then the frame *base* quaternion
  and the frame quaternion (i16/2^14), exposure (u16/2^8 ms), gain, AWB red and blue
  gains (u16/2^14), picture horizontal and vertical fields of view (u16/2^8 degrees), link
  goodput (upper 24 bits, kbit/s) and quality (low byte), RSSI, battery, flying state,
  piloting mode (animation in bit 7); then extensions.
- **extensions** (v2, v3; each an identifier, a length in words and its fields):
  timestamp `0x4531` (u64 µs, capture time), follow-me `0x4532`, automation `0x4533`
  (framing target and destination, i32/2^22 degrees and i32/2^16 m, animation, flags),
  thermal `0x4534` (min, max, probe spots, i16/2^5; calibration state; validity flags),
  LFIC `0x4536` (target x, y u16/2^14, location, precisions u32/2^16 m). Unknown
  extensions are skipped by their length.
- **protobuf** (`videometadataproto`): a `vmeta.TimedMetadata` message (drone: quaternion,
  location with WGS84 ellipsoid and EGM96 altitudes, speed; camera: timestamp, base and
  view quaternions, fields of view in radians). Decoded here by a small wire-format
  reader, no protobuf package needed.

A latitude and longitude of 500 mean "no fix": the record's location is invalid. The
altitude keeps its sign (the packed field is read as a signed integer). The frame
quaternion is the camera's orientation as the body frame of docs/formats.md (x forward
along the optical axis, y right, z down) to NED, which is our `frame_quat_*`.

Session metadata (`moov/meta` keys such as `com.parrot.picture.fov`, `udta` atoms such as
`©mak`, `©mod`, `©too`, and the older JSON `©cmt`) is read by `session_metadata`.
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

MIME_PREFIX = "application/octet-stream;type=com.parrot.videometadata"
MIME_V1 = MIME_PREFIX + "1"
MIME_V2 = MIME_PREFIX + "2"
MIME_V3 = MIME_PREFIX + "3"
MIME_PROTO = MIME_PREFIX + "proto"

V1_STREAMING_ID = 0x5031
V2_ID = 0x5032
V3_ID = 0x5033
EXT_TIMESTAMP_ID = 0x4531
EXT_FOLLOWME_ID = 0x4532
EXT_AUTOMATION_ID = 0x4533
EXT_THERMAL_ID = 0x4534
EXT_LFIC_ID = 0x4536
V1_RECORDING_SIZE = 60
V1_STREAMING_BASIC_SIZE = 28
V1_STREAMING_EXTENDED_SIZE = 56
NO_FIX = 500.0

Quaternion = tuple[float, float, float, float]


class RecordError(ValueError):
    """A record whose bytes do not decode (the caller names the file and the record)."""


@dataclass(slots=True)
class ParrotRecord:
    """One decoded record. Unknown values are None (NaN for the location of a record
    without a fix)."""

    kind: str
    """`v1_recording`, `v1_streaming_basic`, `v1_streaming_extended`, `v2`, `v3`, `proto`."""
    latitude: float = math.nan
    longitude: float = math.nan
    altitude_m: float = math.nan
    """Above the EGM96 geoid (AMSL) where the record says so; else the WGS84 ellipsoid."""
    location_valid: bool = False
    sv_count: int | None = None
    frame_quat: Quaternion | None = None
    """The camera's orientation, body (x forward, y right, z down) -> NED, (w, x, y, z)."""
    frame_base_quat: Quaternion | None = None
    drone_quat: Quaternion | None = None
    drone_euler_rad: tuple[float, float, float] | None = None
    """v1: the drone's yaw, pitch, roll (radians)."""
    camera_pan_tilt_rad: tuple[float, float] | None = None
    speed: tuple[float, float, float] | None = None
    """v2, v3, proto: north, east, down (m/s); v1: x, y, z as written."""
    air_speed: float | None = None
    ground_distance_m: float | None = None
    altitude_above_takeoff_m: float | None = None
    distance_from_home_m: float | None = None
    hfov_deg: float | None = None
    vfov_deg: float | None = None
    exposure_ms: float | None = None
    gain: int | None = None
    awb_gains: tuple[float, float] | None = None
    link_goodput: int | None = None
    link_quality: int | None = None
    wifi_rssi: int | None = None
    battery_percentage: int | None = None
    binning: int | None = None
    animation: int | None = None
    state: int | None = None
    mode: int | None = None
    timestamp_us: int | None = None
    """Frame capture time (monotonic µs, the drone's clock), from the record or extension."""
    extensions: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Decoded extensions by name (`automation`, `thermal`, `lfic`, `followme`); unknown ones
    as `unknown_0x....` with their length."""


# --------------------------------------------------------------------------- fixed point


def _location(lat: float, lon: float, alt_and_sv: int, record: ParrotRecord) -> None:
    record.sv_count = alt_and_sv & 0xFF
    if lat == NO_FIX or lon == NO_FIX:
        record.location_valid = False
        record.sv_count = None
        return
    record.latitude, record.longitude = lat, lon
    record.altitude_m = (alt_and_sv >> 8) / 256.0  # arithmetic shift: the sign is kept
    record.location_valid = True


def _quat(values: tuple[int, ...], shift: int) -> Quaternion:
    s = float(1 << shift)
    return (values[0] / s, values[1] / s, values[2] / s, values[3] / s)


def _target(lat_raw: int, lon_raw: int, alt_raw: int) -> dict[str, Any]:
    lat, lon = lat_raw / 2.0**22, lon_raw / 2.0**22
    valid = lat != NO_FIX and lon != NO_FIX
    return {
        "valid": valid,
        "latitude": lat if valid else math.nan,
        "longitude": lon if valid else math.nan,
        "altitude_m": alt_raw / 65536.0 if valid else math.nan,
    }


# --------------------------------------------------------------------------- v1

_V1_REC = struct.Struct(">Q5h4hhHbBiiiiihhhBB")
_V1_STRM_BASIC = struct.Struct(">HH5h4hhHbB")
_V1_STRM_EXT = struct.Struct(">HH5h4hhHbBiiiiihhhBB")


def _v1_common(record: ParrotRecord, angles: tuple[int, ...], quat: tuple[int, ...]) -> None:
    record.drone_euler_rad = (angles[0] / 4096.0, angles[1] / 4096.0, angles[2] / 4096.0)
    record.camera_pan_tilt_rad = (angles[3] / 4096.0, angles[4] / 4096.0)
    record.frame_quat = _quat(quat, 12)


def _v1_tail(record: ParrotRecord, v: tuple[int, ...]) -> None:
    lat, lon, alt_sv, alt, dist, sx, sy, sz, state, mode = v
    _location(lat / 2.0**20, lon / 2.0**20, alt_sv, record)
    record.altitude_above_takeoff_m = alt / 65536.0
    record.distance_from_home_m = dist / 65536.0
    record.speed = (sx / 256.0, sy / 256.0, sz / 256.0)
    record.binning, record.state = state >> 7, state & 0x7F
    record.animation, record.mode = mode >> 7, mode & 0x7F


def _decode_v1_recording(raw: bytes) -> ParrotRecord:
    if len(raw) < V1_RECORDING_SIZE:
        raise RecordError(f"{len(raw)} bytes, a v1 recording record has {V1_RECORDING_SIZE}")
    v = _V1_REC.unpack_from(raw)
    record = ParrotRecord("v1_recording", timestamp_us=v[0])
    _v1_common(record, v[1:6], v[6:10])
    record.exposure_ms, record.gain, record.wifi_rssi, record.battery_percentage = (
        v[10] / 256.0,
        v[11],
        v[12],
        v[13],
    )
    _v1_tail(record, v[14:])
    return record


def _decode_v1_streaming(raw: bytes) -> ParrotRecord:
    if len(raw) >= V1_STREAMING_EXTENDED_SIZE:
        v = _V1_STRM_EXT.unpack_from(raw)
        record = ParrotRecord("v1_streaming_extended")
    elif len(raw) >= V1_STREAMING_BASIC_SIZE:
        v = _V1_STRM_BASIC.unpack_from(raw)
        record = ParrotRecord("v1_streaming_basic")
    else:
        raise RecordError(f"{len(raw)} bytes, too short for a v1 streaming record")
    _v1_common(record, v[2:7], v[7:11])
    record.exposure_ms, record.gain, record.wifi_rssi, record.battery_percentage = (
        v[11] / 256.0,
        v[12],
        v[13],
        v[14],
    )
    if record.kind == "v1_streaming_extended":
        _v1_tail(record, v[15:])
    return record


# --------------------------------------------------------------------------- v2, v3

_HEADER = struct.Struct(">HH")
_V2_BASE = struct.Struct(">HHiiii4h4h4hhhhHBBbB")
_V3_BASE = struct.Struct(">HHiiii4h4h4h4hHHHHHHIbBBB")
_EXT_AUTOMATION = struct.Struct(">HHiiiiiiBBH")
_EXT_FOLLOWME = struct.Struct(">HHiiiBBBBII")
_EXT_THERMAL = struct.Struct(">HH9hBB")
_EXT_LFIC = struct.Struct(">HHHHiiiII")


def _extensions(raw: bytes, pos: int, record: ParrotRecord) -> None:
    """The extensions after the base structure (each: id, length in words, fields)."""
    while pos + 4 <= len(raw):
        ext_id, words = _HEADER.unpack_from(raw, pos)
        end = pos + 4 + 4 * words
        if end > len(raw):
            raise RecordError(
                f"extension 0x{ext_id:04x} at byte {pos} claims {4 * words} bytes, "
                f"{len(raw) - pos - 4} remain"
            )
        body = raw[pos:end]
        try:
            if ext_id == EXT_TIMESTAMP_ID:
                (record.timestamp_us,) = struct.unpack_from(">Q", body, 4)
            elif ext_id == EXT_AUTOMATION_ID:
                v = _EXT_AUTOMATION.unpack_from(body)
                record.extensions["automation"] = {
                    "framing_target": _target(*v[2:5]),
                    "flight_destination": _target(*v[5:8]),
                    "animation": v[8],
                    "followme_enabled": v[9] & 1,
                    "lookatme_enabled": (v[9] >> 1) & 1,
                    "angle_locked": (v[9] >> 2) & 1,
                }
            elif ext_id == EXT_FOLLOWME_ID:
                v = _EXT_FOLLOWME.unpack_from(body)
                record.extensions["followme"] = {
                    "target": _target(*v[2:5]),
                    "enabled": v[5] & 1,
                    "mode": (v[5] >> 1) & 1,
                    "angle_locked": (v[5] >> 2) & 1,
                    "animation": v[6],
                }
            elif ext_id == EXT_THERMAL_ID:
                v = _EXT_THERMAL.unpack_from(body)
                spots = {}
                for k, name in enumerate(("min", "max", "probe")):
                    x, y, temp = (c / 32.0 for c in v[2 + 3 * k : 5 + 3 * k])
                    spots[name] = {"x": x, "y": y, "temp": temp, "valid": (v[12] >> k) & 1}
                record.extensions["thermal"] = {"calib_state": v[11], **spots}
            elif ext_id == EXT_LFIC_ID:
                v = _EXT_LFIC.unpack_from(body)
                record.extensions["lfic"] = {
                    "target_x": v[2] / 16384.0,
                    "target_y": v[3] / 16384.0,
                    "target_location": _target(*v[4:7]),
                    "estimated_precision_m": v[7] / 65536.0,
                    "grid_precision_m": v[8] / 65536.0,
                }
            else:
                record.extensions[f"unknown_0x{ext_id:04x}"] = {"bytes": 4 * words}
        except struct.error as error:
            raise RecordError(f"extension 0x{ext_id:04x} at byte {pos} is cut") from error
        pos = end


def _check_length(raw: bytes, base_size: int, name: str) -> None:
    _, words = _HEADER.unpack_from(raw)
    if len(raw) < base_size:
        raise RecordError(f"{len(raw)} bytes, a {name} record has at least {base_size}")
    if 4 + 4 * words > len(raw):
        raise RecordError(f"its header claims {4 + 4 * words} bytes, the sample has {len(raw)}")


def _decode_v2(raw: bytes) -> ParrotRecord:
    _check_length(raw, _V2_BASE.size, "v2")
    v = _V2_BASE.unpack_from(raw)
    record = ParrotRecord("v2", ground_distance_m=v[2] / 65536.0)
    _location(v[3] / 2.0**22, v[4] / 2.0**22, v[5], record)
    record.speed = (v[6] / 256.0, v[7] / 256.0, v[8] / 256.0)
    record.air_speed = v[9] / 256.0
    record.drone_quat = _quat(v[10:14], 14)
    record.frame_quat = _quat(v[14:18], 14)
    record.camera_pan_tilt_rad = (v[18] / 4096.0, v[19] / 4096.0)
    record.exposure_ms, record.gain = v[20] / 256.0, v[21]
    record.binning, record.state = v[22] >> 7, v[22] & 0x7F
    record.animation, record.mode = v[23] >> 7, v[23] & 0x7F
    record.wifi_rssi, record.battery_percentage = v[24], v[25]
    _, words = _HEADER.unpack_from(raw)
    _extensions(raw[: 4 + 4 * words], _V2_BASE.size, record)
    return record


def _decode_v3(raw: bytes) -> ParrotRecord:
    _check_length(raw, _V3_BASE.size, "v3")
    v = _V3_BASE.unpack_from(raw)
    record = ParrotRecord("v3", ground_distance_m=v[2] / 65536.0)
    _location(v[3] / 2.0**22, v[4] / 2.0**22, v[5], record)
    record.speed = (v[6] / 256.0, v[7] / 256.0, v[8] / 256.0)
    record.air_speed = v[9] / 256.0
    record.drone_quat = _quat(v[10:14], 14)
    record.frame_base_quat = _quat(v[14:18], 14)
    record.frame_quat = _quat(v[18:22], 14)
    record.exposure_ms, record.gain = v[22] / 256.0, v[23]
    record.awb_gains = (v[24] / 16384.0, v[25] / 16384.0)
    record.hfov_deg, record.vfov_deg = v[26] / 256.0, v[27] / 256.0
    record.link_goodput, record.link_quality = v[28] >> 8, v[28] & 0xFF
    record.wifi_rssi, record.battery_percentage = v[29], v[30]
    record.state = v[31]
    record.animation, record.mode = v[32] >> 7, v[32] & 0x7F
    _, words = _HEADER.unpack_from(raw)
    _extensions(raw[: 4 + 4 * words], _V3_BASE.size, record)
    return record


# --------------------------------------------------------------------------- protobuf


def _varint(raw: bytes, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if pos >= len(raw):
            raise RecordError("a protobuf varint is cut")
        byte = raw[pos]
        value |= (byte & 0x7F) << shift
        pos += 1
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise RecordError("a protobuf varint is longer than 10 bytes")


def _fields(raw: bytes) -> dict[int, list[Any]]:
    """The fields of a protobuf message: number -> values (ints for varints, bytes for
    fixed32, fixed64 and length-delimited ones)."""
    out: dict[int, list[Any]] = {}
    pos = 0
    while pos < len(raw):
        key, pos = _varint(raw, pos)
        number, wire = key >> 3, key & 7
        value: Any
        if wire == 0:
            value, pos = _varint(raw, pos)
        elif wire == 1:
            value, pos = raw[pos : pos + 8], pos + 8
        elif wire == 2:
            length, pos = _varint(raw, pos)
            value, pos = raw[pos : pos + length], pos + length
        elif wire == 5:
            value, pos = raw[pos : pos + 4], pos + 4
        else:
            raise RecordError(f"protobuf wire type {wire} (field {number}) is not supported")
        if pos > len(raw) or number == 0:
            raise RecordError(f"protobuf field {number} is cut or invalid")
        out.setdefault(number, []).append(value)
    return out


def _f32(fields: Mapping[int, list[Any]], number: int, default: float = 0.0) -> float:
    values = fields.get(number)
    if not values or not isinstance(values[-1], bytes) or len(values[-1]) != 4:
        return default
    return float(struct.unpack("<f", values[-1])[0])


def _f64(fields: Mapping[int, list[Any]], number: int, default: float = 0.0) -> float:
    values = fields.get(number)
    if not values or not isinstance(values[-1], bytes) or len(values[-1]) != 8:
        return default
    return float(struct.unpack("<d", values[-1])[0])


def _int(fields: Mapping[int, list[Any]], number: int) -> int | None:
    values = fields.get(number)
    return int(values[-1]) if values and isinstance(values[-1], int) else None


def _message(fields: Mapping[int, list[Any]], number: int) -> dict[int, list[Any]] | None:
    values = fields.get(number)
    if not values or not isinstance(values[-1], bytes):
        return None
    return _fields(values[-1])


def _proto_quat(fields: Mapping[int, list[Any]], number: int) -> Quaternion | None:
    q = _message(fields, number)
    if q is None:
        return None
    return (_f32(q, 1), _f32(q, 2), _f32(q, 3), _f32(q, 4))


def _proto_location(loc: Mapping[int, list[Any]], record: ParrotRecord) -> None:
    record.latitude, record.longitude = _f64(loc, 1, math.nan), _f64(loc, 2, math.nan)
    amsl, ellipsoid = _f64(loc, 7), _f64(loc, 3)
    record.altitude_m = amsl if amsl != 0.0 else ellipsoid if ellipsoid != 0.0 else math.nan
    record.sv_count = _int(loc, 4)
    record.location_valid = math.isfinite(record.latitude) and math.isfinite(record.longitude)


def _decode_proto(raw: bytes) -> ParrotRecord:
    top = _fields(raw)
    record = ParrotRecord("proto")
    drone = _message(top, 1)
    if drone is not None:
        record.drone_quat = _proto_quat(drone, 1)
        location = _message(drone, 2)
        if location is not None:
            _proto_location(location, record)
        record.ground_distance_m = _f64(drone, 3)
        ato = _f64(drone, 13, math.nan)
        record.altitude_above_takeoff_m = None if math.isnan(ato) else ato
        speed = _message(drone, 4)
        if speed is not None:
            record.speed = (_f32(speed, 1), _f32(speed, 2), _f32(speed, 3))
        battery = _int(drone, 5)
        if battery is not None:
            record.battery_percentage = (battery >> 1) ^ -(battery & 1)  # zigzag (sint32)
        record.state, record.mode = _int(drone, 7), _int(drone, 12)
    camera = _message(top, 2)
    if camera is not None:
        record.timestamp_us = _int(camera, 1)
        record.frame_base_quat = _proto_quat(camera, 2)
        record.frame_quat = _proto_quat(camera, 3)
        record.exposure_ms = _f32(camera, 4)
        record.gain = _int(camera, 5)
        hfov, vfov = _f32(camera, 8), _f32(camera, 9)
        record.hfov_deg = math.degrees(hfov) if hfov > 0 else None
        record.vfov_deg = math.degrees(vfov) if vfov > 0 else None
        location = _message(camera, 13)
        if location is not None and not record.location_valid:
            _proto_location(location, record)
    return record


# --------------------------------------------------------------------------- entry points


def decode_record(raw: bytes, mime: str | None = None) -> ParrotRecord:
    """Decode one metadata sample. The MIME format of the track picks protobuf or v1
    recording records; otherwise the record's identifier says what it is.

    Raises `RecordError` (a `ValueError`) saying what does not decode."""
    try:
        if mime is not None and mime.strip().endswith("videometadataproto"):
            return _decode_proto(raw)
        if len(raw) < 4:
            raise RecordError(f"{len(raw)} bytes: too short for a record")
        (ident,) = struct.unpack_from(">H", raw)
        if ident == V3_ID:
            return _decode_v3(raw)
        if ident == V2_ID:
            return _decode_v2(raw)
        if ident == V1_STREAMING_ID:
            return _decode_v1_streaming(raw)
        if mime is not None and mime.strip().endswith("videometadata1"):
            return _decode_v1_recording(raw)
        raise RecordError(f"unknown record identifier 0x{ident:04x} (MIME {mime!r})")
    except struct.error as error:
        raise RecordError(f"cut record: {error}") from error


# --------------------------------------------------------------------------- many at once

_V3_DTYPE = np.dtype(
    [
        ("id", ">u2"),
        ("words", ">u2"),
        ("ground", ">i4"),
        ("lat", ">i4"),
        ("lon", ">i4"),
        ("alt_sv", ">i4"),
        ("speed", ">i2", (4,)),
        ("drone_quat", ">i2", (4,)),
        ("base_quat", ">i2", (4,)),
        ("frame_quat", ">i2", (4,)),
        ("exposure", ">u2"),
        ("gain", ">u2"),
        ("awb", ">u2", (2,)),
        ("fov", ">u2", (2,)),
        ("link", ">u4"),
        ("rssi", "i1"),
        ("battery", "u1"),
        ("state", "u1"),
        ("mode", "u1"),
    ]
)
_V2_DTYPE = np.dtype(
    [
        ("id", ">u2"),
        ("words", ">u2"),
        ("ground", ">i4"),
        ("lat", ">i4"),
        ("lon", ">i4"),
        ("alt_sv", ">i4"),
        ("speed", ">i2", (4,)),
        ("drone_quat", ">i2", (4,)),
        ("frame_quat", ">i2", (4,)),
        ("pan_tilt", ">i2", (2,)),
        ("exposure", ">i2"),
        ("gain", ">u2"),
        ("state", "u1"),
        ("mode", "u1"),
        ("rssi", "i1"),
        ("battery", "u1"),
    ]
)
assert _V3_DTYPE.itemsize == _V3_BASE.size and _V2_DTYPE.itemsize == _V2_BASE.size


@dataclass
class RecordArrays:
    """What the telemetry needs of many records, one value per record (NaN where unknown)."""

    kind: list[str]
    latitude: npt.NDArray[np.float64]
    longitude: npt.NDArray[np.float64]
    altitude_m: npt.NDArray[np.float64]
    location_valid: npt.NDArray[np.bool_]
    frame_quat: npt.NDArray[np.float64]
    speed_ned: npt.NDArray[np.float64]
    hfov_deg: npt.NDArray[np.float64]
    vfov_deg: npt.NDArray[np.float64]
    timestamp_us: npt.NDArray[np.float64]
    """The frame's capture time (µs, the drone's monotonic clock: v1 recording records, the
    v2 and v3 timestamp extension, protobuf's camera timestamp); NaN where not given."""
    errors: dict[int, str]
    """The records that do not decode: index -> what is wrong."""


def _gather(
    buffer: npt.NDArray[np.uint8], offsets: npt.NDArray[np.int64], width: int
) -> np.ndarray:
    """`(N, width)` bytes from `buffer` at each offset."""
    return buffer[offsets[:, None] + np.arange(width)]


def _walk_extensions(
    buffer: npt.NDArray[np.uint8], starts: npt.NDArray[np.int64], ends: npt.NDArray[np.int64]
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64]]:
    """Whether each record's chain of extensions (from `starts`) ends within `ends`, and
    the frame timestamp of its timestamp extension (µs; NaN without one)."""
    ok = np.ones(len(starts), dtype=bool)
    timestamp = np.full(len(starts), np.nan)
    pos = starts.copy()
    active = pos + 4 <= ends
    while active.any():
        rows = np.flatnonzero(active)
        head = _gather(buffer, pos[rows], 4).astype(np.int64)
        ident = head[:, 0] * 256 + head[:, 1]
        step = 4 + 4 * (head[:, 2] * 256 + head[:, 3])
        fits = pos[rows] + step <= ends[rows]
        stamped = rows[(ident == EXT_TIMESTAMP_ID) & (step >= 12) & fits]
        if len(stamped):
            raw = np.ascontiguousarray(_gather(buffer, pos[stamped] + 4, 8))
            timestamp[stamped] = raw.view(">u8")[:, 0].astype(np.float64)
        pos[rows] += step
        ok[rows] &= fits & ((ident != EXT_TIMESTAMP_ID) | (step >= 12))  # a cut timestamp
        active = ok & (pos + 4 <= ends)
    return ok, timestamp


def _fill_base(out: RecordArrays, rows: npt.NDArray[np.int64], base: np.ndarray, v3: bool) -> None:
    lat = base["lat"].astype(np.float64) / 2.0**22
    lon = base["lon"].astype(np.float64) / 2.0**22
    valid = (lat != NO_FIX) & (lon != NO_FIX)
    altitude = (base["alt_sv"].astype(np.int64) >> 8) / 256.0
    out.latitude[rows] = np.where(valid, lat, np.nan)
    out.longitude[rows] = np.where(valid, lon, np.nan)
    out.altitude_m[rows] = np.where(valid, altitude, np.nan)
    out.location_valid[rows] = valid
    out.frame_quat[rows] = base["frame_quat"].astype(np.float64) / 2.0**14
    out.speed_ned[rows] = base["speed"][:, :3].astype(np.float64) / 256.0
    if v3:  # 0: not given
        fov = base["fov"].astype(np.float64) / 256.0
        out.hfov_deg[rows] = np.where(fov[:, 0] > 0, fov[:, 0], np.nan)
        out.vfov_deg[rows] = np.where(fov[:, 1] > 0, fov[:, 1], np.nan)


def decode_records(
    buffer: npt.NDArray[np.uint8],
    offsets: npt.NDArray[np.int64],
    sizes: npt.NDArray[np.int64],
    mime: str | None = None,
) -> RecordArrays:
    """Decode the records at `offsets` (of `sizes` bytes) of `buffer` (a file's bytes):
    v3 and v2 records all at once (their base fields and the lengths of their extensions
    checked), the others one by one (`decode_record`). A record that does not decode is
    left NaN and listed in `errors`."""
    n = len(offsets)
    out = RecordArrays(
        kind=[""] * n,
        latitude=np.full(n, np.nan),
        longitude=np.full(n, np.nan),
        altitude_m=np.full(n, np.nan),
        location_valid=np.zeros(n, dtype=bool),
        frame_quat=np.full((n, 4), np.nan),
        speed_ned=np.full((n, 3), np.nan),
        hfov_deg=np.full(n, np.nan),
        vfov_deg=np.full(n, np.nan),
        timestamp_us=np.full(n, np.nan),
        errors={},
    )
    proto = mime is not None and mime.strip().endswith("videometadataproto")
    head = np.zeros((n, 4), dtype=np.uint8)
    long_enough = sizes >= 4
    if long_enough.any():
        head[long_enough] = _gather(buffer, offsets[long_enough], 4)
    ident = head[:, 0].astype(np.int64) * 256 + head[:, 1]
    claimed = 4 + 4 * (head[:, 2].astype(np.int64) * 256 + head[:, 3])
    done = np.zeros(n, dtype=bool)
    for code, dtype, name in ((V3_ID, _V3_DTYPE, "v3"), (V2_ID, _V2_DTYPE, "v2")):
        if proto:
            break
        fits = (ident == code) & long_enough & (sizes >= dtype.itemsize) & (claimed <= sizes)
        rows = np.flatnonzero(fits)
        if len(rows) == 0:
            continue
        starts = offsets[rows]
        fits[rows], stamps = _walk_extensions(
            buffer, starts + dtype.itemsize, starts + claimed[rows]
        )
        out.timestamp_us[rows] = stamps
        rows = np.flatnonzero(fits)
        base = np.ascontiguousarray(_gather(buffer, offsets[rows], dtype.itemsize))
        _fill_base(out, rows, base.view(dtype)[:, 0], code == V3_ID)
        for k in rows.tolist():
            out.kind[k] = name
        done[rows] = True
    for k in np.flatnonzero(~done).tolist():
        raw = bytes(buffer[offsets[k] : offsets[k] + sizes[k]])
        try:
            record = decode_record(raw, mime)
        except RecordError as error:
            out.errors[k] = str(error)
            continue
        out.kind[k] = record.kind
        out.latitude[k], out.longitude[k] = record.latitude, record.longitude
        out.altitude_m[k], out.location_valid[k] = record.altitude_m, record.location_valid
        if record.frame_quat is not None:
            out.frame_quat[k] = record.frame_quat
        if record.speed is not None and record.kind in ("v2", "v3", "proto"):
            out.speed_ned[k] = record.speed
        out.hfov_deg[k] = record.hfov_deg or np.nan
        out.vfov_deg[k] = record.vfov_deg or np.nan
        if record.timestamp_us is not None:
            out.timestamp_us[k] = float(record.timestamp_us)
    return out


# --------------------------------------------------------------------------- session


@dataclass(frozen=True)
class SessionMetadata:
    """A Parrot video's untimed metadata (what is found of it)."""

    maker: str | None = None
    model: str | None = None
    serial_number: str | None = None
    camera_serial_number: str | None = None
    software_version: str | None = None
    picture_hfov_deg: float | None = None
    picture_vfov_deg: float | None = None
    takeoff_location: tuple[float, float, float] | None = None
    """Latitude, longitude (degrees), altitude (m)."""
    principal_point: tuple[float, float] | None = None
    """Normalised to the picture width."""
    items: dict[str, str] = field(default_factory=dict)

    @property
    def is_parrot(self) -> bool:
        return (self.maker or "").strip().lower() == "parrot"


_ISO6709 = re.compile(r"^\s*([+-]\d+(?:\.\d*)?)([+-]\d+(?:\.\d*)?)([+-]\d+(?:\.\d*)?)?")


def parse_iso6709(text: str) -> tuple[float, float, float] | None:
    """`+16.42850589-061.53569552+6.80/` -> (latitude, longitude, altitude or NaN)."""
    match = _ISO6709.match(text)
    if match is None:
        return None
    lat, lon = float(match.group(1)), float(match.group(2))
    alt = float(match.group(3)) if match.group(3) else math.nan
    if lat == NO_FIX or lon == NO_FIX:
        return None
    return lat, lon, alt


def _pair(text: str | None) -> tuple[float, float] | None:
    if not text:
        return None
    parts = re.split(r"[,\s]+", text.strip())
    try:
        a, b = float(parts[0]), float(parts[1])
    except (ValueError, IndexError):
        return None
    return a, b


def _number(text: Any) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def session_metadata(items: Mapping[str, str]) -> SessionMetadata:
    """The session metadata of an MP4's untimed items (`rdc.media.telemetry.mp4.Movie.items`):
    `meta` keys first, then `udta` atoms, then the older JSON comment."""
    get = items.get
    comment: dict[str, Any] = {}
    raw_comment = get("©cmt", "")
    if raw_comment.strip().startswith("{"):
        try:
            parsed = json.loads(raw_comment)
            comment = parsed if isinstance(parsed, dict) else {}
        except json.JSONDecodeError:
            comment = {}
    fov = _pair(get("com.parrot.picture.fov"))
    hfov = fov[0] if fov else _number(get("com.parrot.picture.hfov"))
    vfov = fov[1] if fov else _number(get("com.parrot.picture.vfov"))
    hfov = hfov if hfov is not None else _number(comment.get("picture_hfov"))
    vfov = vfov if vfov is not None else _number(comment.get("picture_vfov"))
    takeoff = None
    text = get("com.parrot.takeoff.loc")
    if text:
        takeoff = parse_iso6709(text)
    elif isinstance(comment.get("takeoff_position"), str):
        parts = [_number(p) for p in comment["takeoff_position"].split(",")]
        if len(parts) >= 2 and parts[0] is not None and parts[1] is not None:
            alt = parts[2] if len(parts) > 2 and parts[2] is not None else math.nan
            if parts[0] != NO_FIX and parts[1] != NO_FIX:
                takeoff = (parts[0], parts[1], alt)
    maker = get("com.apple.quicktime.make") or get("©mak")
    parrot = (maker or "").strip().lower() == "parrot"
    return SessionMetadata(
        maker=maker,
        model=get("com.apple.quicktime.model") or get("©mod"),
        serial_number=get("com.parrot.serial") or (get("©too") if parrot else None),
        camera_serial_number=get("com.parrot.camera.serial"),
        software_version=get("com.apple.quicktime.software")
        or get("©swr")
        or comment.get("software_version"),
        picture_hfov_deg=hfov if hfov and hfov > 0 else None,
        picture_vfov_deg=vfov if vfov and vfov > 0 else None,
        takeoff_location=takeoff,
        principal_point=_pair(get("com.parrot.principal.point")),
        items=dict(items),
    )


def is_parrot_mime(mime: str) -> bool:
    """Whether a `mett` sample entry's MIME format is one of Parrot's."""
    return mime.strip().startswith(MIME_PREFIX)
