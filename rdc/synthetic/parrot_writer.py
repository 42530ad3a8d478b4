"""Parrot v3 metadata records written from values: the synthetic scenes' Parrot tracks
(`rdc.synthetic.telemetry`, added to the MP4 by `rdc.synthetic.mp4_writer`). The layout is
the reader's, `rdc.media.telemetry.parrot`, which decodes them back.
"""

from __future__ import annotations

import struct

from rdc.media.telemetry.parrot import (
    _HEADER,
    _V3_BASE,
    EXT_TIMESTAMP_ID,
    NO_FIX,
    V3_ID,
    Quaternion,
)


def _fixed(value: float, shift: int, bits: int, *, signed: bool = True) -> int:
    scaled = round(value * (1 << shift))
    low, high = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    if not low <= scaled <= high:
        raise ValueError(f"{value} does not fit a {bits}-bit field with {shift} fraction bits")
    return scaled


def encode_v3(
    *,
    latitude: float | None,
    longitude: float | None,
    altitude_m: float,
    frame_quat: Quaternion,
    drone_quat: Quaternion | None = None,
    frame_base_quat: Quaternion | None = None,
    speed_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
    hfov_deg: float = 0.0,
    vfov_deg: float = 0.0,
    sv_count: int = 12,
    ground_distance_m: float = 0.0,
    timestamp_us: int | None = None,
    battery_percentage: int = 80,
    state: int = 3,
    mode: int = 0,
) -> bytes:
    """A v3 record (with a timestamp extension when `timestamp_us` is given), each value
    rounded to its field's resolution. `latitude` None: no fix (500, 500)."""
    valid = latitude is not None and longitude is not None
    lat = latitude if valid and latitude is not None else NO_FIX
    lon = longitude if valid and longitude is not None else NO_FIX
    altitude = _fixed(altitude_m if valid else NO_FIX, 8, 24)
    alt_sv = ((altitude << 8) & 0xFFFFFF00) | (sv_count & 0xFF if valid else 0)
    alt_sv = alt_sv - (1 << 32) if alt_sv >= 1 << 31 else alt_sv

    def q14(q: Quaternion) -> list[int]:
        return [_fixed(c, 14, 16) for c in q]

    base = _V3_BASE.pack(
        V3_ID,
        0,
        _fixed(ground_distance_m, 16, 32),
        _fixed(lat, 22, 32),
        _fixed(lon, 22, 32),
        alt_sv,
        *(_fixed(s, 8, 16) for s in speed_ned),
        0,
        *q14(drone_quat or frame_quat),
        *q14(frame_base_quat or frame_quat),
        *q14(frame_quat),
        0,
        0,
        1 << 14,
        1 << 14,
        _fixed(hfov_deg, 8, 16, signed=False),
        _fixed(vfov_deg, 8, 16, signed=False),
        0,
        0,
        battery_percentage,
        state,
        mode & 0x7F,
    )
    extensions = b""
    if timestamp_us is not None:
        extensions = _HEADER.pack(EXT_TIMESTAMP_ID, 2) + struct.pack(">Q", timestamp_us)
    raw = base + extensions
    return _HEADER.pack(V3_ID, (len(raw) - 4) // 4) + raw[4:]
