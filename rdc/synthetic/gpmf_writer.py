"""GoPro GPMF payloads, and a GoPro-like `gpmd` track added to an MP4.

The layout is GoPro's (gopro/gpmf-parser's README; read back by
`rdc.media.telemetry.gpmf`): items of a FourCC key, a type character, a structure size
and a repeat, big-endian, each padded to 4 bytes; `DEVC` devices nest `STRM` streams,
whose properties (`STNM`, `TSMP`, `UNIT`, `TYPE`, `SCAL`) come before their data.

- `klv`, `nest`, `numbers`, `text`: one item;
- `gps5_payloads`: a camera's GPS5 stream (latitude, longitude, altitude, 2D and 3D speed,
  `SCAL` 1e7, 1e7, 1000, 1000, 100 as GoPro writes it), with `GPSF` (fix) and `GPSP`
  (DOP x 100), cut into payloads of `payload_s`;
- `add_gpmf_track`: the payloads as the `gpmd` track of an MP4 (`rdc.synthetic.mp4_writer`).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.synthetic.mp4_writer import add_metadata_track

GPS5_SCALE = (1e7, 1e7, 1000.0, 1000.0, 100.0)
"""The divisors GoPro cameras write for GPS5's five fields."""

_FORMATS = {"b": "b", "B": "B", "s": "h", "S": "H", "l": "i", "L": "I", "j": "q", "J": "Q"}
_FORMATS |= {"f": "f", "d": "d", "q": "i", "Q": "q"}


def klv(key: str, kind: str, size: int, repeat: int, data: bytes) -> bytes:
    """One item: its 8-byte header and `data` (`size * repeat` bytes), padded to 4 bytes."""
    if len(key) != 4 or len(data) != size * repeat or not (0 < size < 256 or repeat == 0):
        raise ValueError(f"{key!r}: {len(data)} bytes for {repeat} samples of {size}")
    kind_byte = 0 if kind == "" else ord(kind)
    header = struct.pack(">4sBBH", key.encode("latin-1"), kind_byte, size, repeat)
    return header + data + bytes(-len(data) % 4)


def nest(key: str, items: Sequence[bytes]) -> bytes:
    """A nesting item (type 0: `DEVC`, `STRM`) around `items`."""
    data = b"".join(items)
    if len(data) <= 0xFFFF:
        return klv(key, "", 1, len(data), data)
    return klv(key, "", 4, len(data) // 4, data)


def numbers(key: str, kind: str, rows: npt.ArrayLike) -> bytes:
    """`rows` (one row per sample) as an item of the simple type `kind` (`l`, `S`, `f`...)
    or, with `kind` a `TYPE` string of several fields (`LllllsssS`), as a structure (`?`)."""
    values = np.atleast_2d(np.asarray(rows))
    if len(kind) == 1:
        fmt = ">" + _FORMATS[kind] * values.shape[1]
        size = struct.calcsize(fmt)
        data = b"".join(struct.pack(fmt, *(_cast(kind, v) for v in row)) for row in values)
        return klv(key, kind, size, len(values), data)
    fmt = ">" + "".join(_FORMATS[k] for k in kind)
    size = struct.calcsize(fmt)
    data = b"".join(
        struct.pack(fmt, *(_cast(k, v) for k, v in zip(kind, row, strict=True))) for row in values
    )
    return klv(key, "?", size, len(values), data)


def _cast(kind: str, value: object) -> int | float:
    number = float(value)  # type: ignore[arg-type]
    return number if kind in ("f", "d") else round(number)


def text(key: str, value: str, size: int = 1) -> bytes:
    """A character item (`STNM`, `DVNM`; `size` per sample: `UNIT` of 3-byte units)."""
    data = value.encode("latin-1")
    return klv(key, "c", size, len(data) // size, data)


def gps5_payloads(
    times_s: npt.ArrayLike,
    latitude: npt.ArrayLike,
    longitude: npt.ArrayLike,
    altitude_m: npt.ArrayLike,
    *,
    payload_s: float = 1.0,
    fix: Sequence[int] | None = None,
    device: str = "Camera",
) -> tuple[list[bytes], npt.NDArray[np.float64]]:
    """The payloads (one `DEVC` with a GPS5 `STRM` each, about every `payload_s` seconds
    from 0, each boundary halfway between two samples) of GPS samples at `times_s`, and
    each payload's start time. `fix` gives each payload's `GPSF` (3 by default; 0: no
    lock)."""
    times = np.asarray(times_s, dtype=np.float64)
    rows = np.column_stack(
        [latitude, longitude, altitude_m, np.zeros(len(times)), np.zeros(len(times))]
    )
    count = max(1, int(np.ceil((times.max() + 1e-9) / payload_s))) if len(times) else 1
    starts = np.arange(count, dtype=np.float64) * payload_s
    for k in range(1, count):  # a boundary falls between two samples, as a camera's does
        before, after = times[times < starts[k]], times[times >= starts[k]]
        if len(before) and len(after):
            starts[k] = (before.max() + after.min()) / 2
    ends = np.append(starts[1:], np.inf)
    payloads: list[bytes] = []
    total = 0
    for i, (start, end) in enumerate(zip(starts, ends, strict=True)):
        inside = (times >= start) & (times < end)
        scaled = rows[inside] * np.array(GPS5_SCALE)
        total += int(inside.sum())
        stream = [
            numbers("TSMP", "L", [[total]]),
            text("STNM", "GPS (Lat., Long., Alt., 2D speed, 3D speed)"),
            numbers("GPSF", "L", [[3 if fix is None else fix[i]]]),
            numbers("GPSP", "S", [[150]]),
            text("UNIT", "degdegm\0\0m/sm/s", size=3),
            numbers("SCAL", "l", [[s] for s in GPS5_SCALE]),
            numbers("GPS5", "l", scaled) if len(scaled) else klv("GPS5", "l", 20, 0, b""),
        ]
        payloads.append(
            nest("DEVC", [numbers("DVID", "L", [[1]]), text("DVNM", device), nest("STRM", stream)])
        )
    return payloads, starts


def add_gpmf_track(path: Path | str, payloads: Sequence[bytes], starts_s: npt.ArrayLike) -> None:
    """Rewrite the MP4 at `path` with `payloads` as its `gpmd` track ("GoPro MET"), each at
    its start time (`rdc.synthetic.mp4_writer.add_metadata_track`)."""
    add_metadata_track(
        path,
        list(payloads),
        np.asarray(starts_s, dtype=np.float64),
        "",
        handler_name="GoPro MET",
        sample_entry="gpmd",
    )
