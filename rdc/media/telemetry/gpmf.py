"""GoPro's GPMF telemetry: the payloads of a GoPro MP4's `gpmd` track, decoded, and the
positions (and a drone's attitude) rdc takes from them.

A GoPro camera (HERO5 and later, Fusion, MAX) writes a metadata track (handler `meta`,
sample entry `gpmd`); each sample is a *payload* of about one second in GPMF, GoPro's
KLV format (gopro/gpmf-parser's README), all big-endian:

- every item is an 8-byte header, a FourCC key, a type character, a structure size (bytes
  per sample, 1 byte) and a repeat (samples, 16 bits), then `size * repeat` bytes padded
  to a multiple of 4;
- type 0 nests items: `DEVC` (one device: `DVID` its id, `DVNM` its name, "Camera" or
  "GoPro Karma v1.0") holds `STRM`s (one stream each);
- in a stream, properties come before the data they describe and hold until the stream
  ends: `STNM` (its name), `UNIT`/`SIUN` (units), `SCAL` (divisors: one for every value,
  or one per field), `TYPE` (the fields of a complex structure, type `?`, e.g.
  `LllllsssS`; `f[8]` repeats a field), `TSMP` (the samples delivered since the recording
  started, this payload's included), `STMP` (the payload's first sample's time, µs),
  `EMPT`, `TICK`;
- types: `b B s S l L j J` (signed and unsigned 8 to 64-bit integers), `f d` (floats),
  `q Q` (fixed point Q15.16 and Q31.32), `c` (characters), `F` (a FourCC), `G` (16-byte
  id), `U` (a UTC date string), `?` (a `TYPE` structure).

What rdc takes (`decode_gpmf_track`), the first found of:

- `GPS9` (HERO11 and later): latitude, longitude (degrees), altitude (m), 2D and 3D
  speed, days since 2000, seconds since midnight, DOP, fix (0: none, 2: 2D, 3: 3D);
- `GPS5` (HERO5 to HERO12): latitude, longitude, altitude, 2D and 3D speed, with the
  stream's `GPSF` (fix, per payload) and `GPSP` (DOP x 100);
- `GLPI` (the Karma drone's MAVLink GLOBAL_POSITION_INT, its own device): time since the
  drone booted (s), latitude, longitude, altitude above sea level, height above the
  take-off point (m), speed north, east, down (m/s), heading;
- `GPRI` (the Karma's GPS_RAW_INT, when it has no `GLPI`): time (µs), latitude,
  longitude, altitude, horizontal and vertical precision, speed, course, fix type (2 and
  up: a fix), satellites;

and the Karma's `ATTD` (MAVLink ATTITUDE: time, roll, pitch, yaw in radians, their
rates): the *aircraft's* attitude, given with each position as `drone_deg`. It is not the
camera's orientation: the camera hangs on a stabilised gimbal, whose angles the track does
not give (docs/telemetry.md, "GoPro MP4s").

Times: a camera's samples (`GPS5`, `GPS9`) are placed on the track's timeline by a
straight line through the payloads' boundaries against the sample counts there (where a
payload starts, its previous samples end: between sample `TSMP - repeat - 1` and the
next; not the first payload's start nor the last one's end, inside which the recording
started and stopped), which gives the sensor's own rate and evens out the jitter in the
payloads' sizes (half a sample interval off at most, where a boundary falls next to a
sample, against a whole one for samples spread evenly over each payload, as without
`TSMP`); with `STMP`
in every payload, each payload's first sample is at its `STMP`. A drone's records carry
their time on the drone's clock: the straight line that maps that clock onto the track's
timeline is the one that puts every record inside the payload that carries it with the
widest margin (a linear programme; the drone's clock may run a little fast or slow
against the camera's). A record's time is when the camera received it: the link's
latency is not removed."""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

SAMPLE_ENTRY = "gpmd"
"""The sample entry type of a GPMF track."""

_HEADER = struct.Struct(">4sBBH")
_NUMERIC = {
    "b": "i1",
    "B": "u1",
    "s": ">i2",
    "S": ">u2",
    "l": ">i4",
    "L": ">u4",
    "j": ">i8",
    "J": ">u8",
    "f": ">f4",
    "d": ">f8",
    "q": ">i4",
    "Q": ">i8",
}
_FIXED_POINT = {"q": 2.0**16, "Q": 2.0**32}
_BYTES = {"c": 1, "F": 4, "G": 16, "U": 16}
_TYPE_FIELD = re.compile(r"([A-Za-z?])(?:\[(\d+)\])?")
#: Keys that describe the data after them in a stream, or the device, rather than data.
PROPERTIES = frozenset(
    {"DVID", "DVNM", "STNM", "RMRK", "SCAL", "SIUN", "UNIT", "TYPE", "TSMP", "TIMO", "EMPT"}
    | {"TICK", "TOCK", "STMP", "ORIN", "ORIO", "MTRX"}
)
#: The fields rdc reads from each position or attitude key, and the count it expects.
FIELD_COUNTS = {"GPS5": 5, "GPS9": 9, "GLPI": 9, "GPRI": 10, "ATTD": 7}
#: The position keys, best first.
POSITION_KEYS = ("GPS9", "GPS5", "GLPI", "GPRI")
#: Keys whose first field is the time of the record on its device's clock (seconds).
TIMESTAMPED = frozenset({"GLPI", "GPRI", "ATTD"})


class GpmfError(ValueError):
    """A payload that does not decode (the caller names the file and the payload)."""


@dataclass
class Stream:
    """One `STRM` of one payload: every data key's samples, scaled (rows: samples)."""

    device: str
    """The `DVNM` of its `DEVC` (empty without one)."""
    device_id: int
    name: str = ""
    """`STNM`."""
    values: dict[str, F64] = field(default_factory=dict)
    """`(repeat, fields)` numbers per key (NaN for text fields)."""
    texts: dict[str, str] = field(default_factory=dict)
    """Keys of characters (`c`, `U`): `STNM`, `UNIT`, `GPSU`..."""
    tsmp: int | None = None
    stmp_us: float | None = None
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- KLV


def iter_klv(
    raw: bytes, start: int = 0, end: int | None = None
) -> Iterator[tuple[str, int, int, int, int]]:
    """`(key, type, size, repeat, data offset)` of each item from `start` to `end`.

    Zero padding after the last item ends it; `GpmfError` for an item longer than what
    remains or a key that is not 4 printable characters."""
    end = len(raw) if end is None else end
    pos = start
    while pos + 8 <= end:
        key_bytes, kind, size, repeat = _HEADER.unpack_from(raw, pos)
        if key_bytes == b"\0\0\0\0":
            return
        if not all(32 <= c < 127 for c in key_bytes):
            raise GpmfError(f"byte {pos}: {key_bytes!r} is not a GPMF key")
        length = size * repeat
        data = pos + 8
        if data + length > end:
            key = key_bytes.decode("latin-1")
            raise GpmfError(f"{key} at byte {pos} claims {length} bytes, {end - data} remain")
        yield key_bytes.decode("latin-1"), kind, size, repeat, data
        pos = data + ((length + 3) & ~3)


def type_fields(type_string: str) -> list[str]:
    """The field types of a `TYPE` string, arrays expanded (`f[3]L` -> f, f, f, L)."""
    fields: list[str] = []
    pos = 0
    text = type_string.rstrip("\0")
    while pos < len(text):
        match = _TYPE_FIELD.match(text, pos)
        if match is None:
            raise GpmfError(f"TYPE {type_string!r}: {text[pos]!r} is not a field type")
        fields.extend(match.group(1) * int(match.group(2) or 1))
        pos = match.end()
    return fields


def _dtype(fields: Sequence[str]) -> np.dtype:
    parts = []
    for i, kind in enumerate(fields):
        if kind in _NUMERIC:
            parts.append((f"f{i}", _NUMERIC[kind]))
        elif kind in _BYTES:
            parts.append((f"f{i}", f"S{_BYTES[kind]}"))
        else:
            raise GpmfError(f"field type {kind!r} cannot be decoded")
    return np.dtype(parts)


def decode_values(
    raw: bytes, kind: str, size: int, repeat: int, offset: int, complex_type: str = ""
) -> F64:
    """`(repeat, fields)` float64 values of an item (NaN for text fields), fixed point
    converted, not yet scaled. `kind` `?` reads the fields of `complex_type`."""
    if kind == "?":
        fields = type_fields(complex_type)
        if not fields:
            raise GpmfError("a structure (type '?') without a TYPE before it")
    elif kind in _NUMERIC:
        width = np.dtype(_NUMERIC[kind]).itemsize
        if size % width:
            raise GpmfError(f"structure size {size} is not a multiple of {kind!r}'s {width}")
        fields = [kind] * (size // width)
    else:
        raise GpmfError(f"type {kind!r} holds no numbers")
    dtype = _dtype(fields)
    if dtype.itemsize != size:
        raise GpmfError(f"TYPE {complex_type!r} is {dtype.itemsize} bytes, the items {size}")
    records = np.frombuffer(raw, dtype=dtype, count=repeat, offset=offset)
    out = np.full((repeat, len(fields)), np.nan)
    for i, kind_i in enumerate(fields):
        if kind_i in _NUMERIC:
            column = records[f"f{i}"].astype(np.float64)
            out[:, i] = column / _FIXED_POINT.get(kind_i, 1.0)
    return out


def _scaled(values: F64, scale: F64 | None, key: str, notes: list[str]) -> F64:
    if scale is None or len(scale) == 0:
        return values
    if len(scale) not in (1, values.shape[1]):
        notes.append(f"{key}: {len(scale)} SCAL values for {values.shape[1]} fields: not scaled")
        return values
    with np.errstate(divide="ignore", invalid="ignore"):
        return values / np.where(scale == 0, np.nan, scale)


def _text(raw: bytes, offset: int, length: int) -> str:
    return raw[offset : offset + length].split(b"\0", 1)[0].decode("latin-1")


def _stream(raw: bytes, start: int, end: int, device: str, device_id: int) -> Stream:
    stream = Stream(device, device_id)
    scale: F64 | None = None
    complex_type = ""
    for key, kind, size, repeat, offset in iter_klv(raw, start, end):
        length = size * repeat
        char = chr(kind) if kind else ""
        if key == "TYPE":
            complex_type = raw[offset : offset + length].decode("latin-1")
        elif key == "SCAL":
            scale = decode_values(raw, char, size, repeat, offset).reshape(-1)
        elif key == "TSMP" and char in _NUMERIC:
            stream.tsmp = int(decode_values(raw, char, size, repeat, offset)[0, 0])
        elif key == "STMP" and char in _NUMERIC:
            stream.stmp_us = float(decode_values(raw, char, size, repeat, offset)[0, 0])
        elif char in ("c", "U"):
            stream.texts[key] = _text(raw, offset, length)
            if key == "STNM":
                stream.name = stream.texts[key]
        elif key in PROPERTIES or not char or repeat == 0:
            continue
        else:
            try:
                values = decode_values(raw, char, size, repeat, offset, complex_type)
            except GpmfError as error:
                stream.notes.append(f"{key}: {error}")
                continue
            values = _scaled(values, scale, key, stream.notes)
            if key in stream.values and stream.values[key].shape[1] == values.shape[1]:
                values = np.concatenate([stream.values[key], values])
            stream.values[key] = values
    return stream


def decode_payload(raw: bytes) -> list[Stream]:
    """The streams of one GPMF payload (every `DEVC`'s `STRM`s, in order). Raises
    `GpmfError` when its items do not nest."""
    streams: list[Stream] = []
    for key, kind, size, repeat, offset in iter_klv(raw):
        if key != "DEVC" or kind != 0:
            continue
        end = offset + size * repeat
        device, device_id = "", 0
        for sub, sub_kind, sub_size, sub_repeat, sub_offset in iter_klv(raw, offset, end):
            if sub == "DVNM" and sub_kind:
                device = _text(raw, sub_offset, sub_size * sub_repeat)
            elif sub == "DVID" and chr(sub_kind) in _NUMERIC:
                values = decode_values(raw, chr(sub_kind), sub_size, sub_repeat, sub_offset)
                device_id = int(values[0, 0])
            elif sub == "STRM" and sub_kind == 0:
                streams.append(
                    _stream(raw, sub_offset, sub_offset + sub_size * sub_repeat, device, device_id)
                )
    return streams


# --------------------------------------------------------------------------- times


def sample_times(
    starts_s: F64,
    durations_s: F64,
    counts: Sequence[int],
    tsmp: Sequence[int | None],
    stmp_us: Sequence[float | None],
) -> F64:
    """The time of every sample of a camera's stream carried by payloads at `starts_s`
    (lasting `durations_s`, `counts` samples each; module docstring)."""
    counts_a = np.asarray(counts, dtype=np.int64)
    carrying = np.flatnonzero(counts_a > 0)
    if len(carrying) == 0:
        return np.zeros(0)
    starts, durations, n = starts_s[carrying], durations_s[carrying], counts_a[carrying]
    step = durations / n  # evenly over each payload
    first = starts.copy()
    totals = [tsmp[i] for i in carrying.tolist()]
    if len(carrying) > 1 and all(t is not None for t in totals):
        total = np.array(totals, dtype=np.float64)
        # Where one payload starts, the samples before it end: between sample TSMP - n - 1
        # and sample TSMP - n. The first payload's start and the last one's end are left
        # out: the recording starts and stops inside them.
        index, times = total[1:] - n[1:] - 0.5, starts[1:]
        if len(index) > 1:
            slope, intercept = np.polyfit(index, times, 1)
        else:
            slope = float(np.median(durations / n))
            intercept = float(times[0] - slope * index[0])
        if slope > 0 and np.all(np.diff(total) > 0):
            first = intercept + slope * (total - n)
            step = np.full(len(n), slope)
    stamps = [stmp_us[i] for i in carrying.tolist()]
    if all(s is not None for s in stamps):
        stamp = np.array(stamps, dtype=np.float64)
        if np.all(np.diff(stamp) > 0):
            first = starts[0] + (stamp - stamp[0]) * 1e-6
    return np.concatenate([f + s * np.arange(k) for f, s, k in zip(first, step, n, strict=True)])


def clock_map(
    record_times: Sequence[F64], starts_s: F64, durations_s: F64
) -> tuple[float, float, float]:
    """`(offset, rate, margin)`: `track time = offset + rate * record time` for the records
    of each payload (`record_times[i]`: the times, on the device's clock, of the records
    payload i carries), the line that keeps every record inside its payload with the
    widest margin (negative: some record outside by that much). The rate is held within
    5 % of 1, and at 1 with fewer than two payloads."""
    from scipy.optimize import linprog

    used = [i for i, times in enumerate(record_times) if len(times)]
    if not used:
        return 0.0, 1.0, 0.0
    every = np.concatenate([record_times[i] for i in used])
    centre = float(every.mean())
    rows = []
    for i in used:
        x = np.asarray(record_times[i], dtype=np.float64) - centre
        start, end = float(starts_s[i]), float(starts_s[i] + durations_s[i])
        for value in (x.min(), x.max()):
            rows.append(([-1.0, -value, 1.0], -start))  # offset + rate x - margin >= start
            rows.append(([1.0, value, 1.0], end))  # offset + rate x + margin <= end
    a_ub = np.array([r[0] for r in rows])
    b_ub = np.array([r[1] for r in rows])
    rate_bounds = (0.95, 1.05) if len(used) > 1 else (1.0, 1.0)
    result = linprog(
        c=[0.0, 0.0, -1.0],
        A_ub=a_ub,
        b_ub=b_ub,
        bounds=[(None, None), rate_bounds, (None, None)],
        method="highs",
    )
    if not result.success:
        middles = [float(starts_s[i] + durations_s[i] / 2 - np.mean(record_times[i])) for i in used]
        return float(np.median(middles)), 1.0, float("nan")
    offset, rate, margin = (float(v) for v in result.x)
    return offset - rate * centre, rate, margin


# --------------------------------------------------------------------------- the track


@dataclass
class GpmfTelemetry:
    """What rdc takes from a GPMF track: one record per position sample, in time order."""

    key: str
    """The position key read (`POSITION_KEYS`), empty when the track has none."""
    device: str
    time_s: F64
    """On the track's timeline (the MP4's movie timeline), seconds."""
    latitude: F64
    longitude: F64
    altitude_m: F64
    location_valid: npt.NDArray[np.bool_]
    speed_ned: F64
    """`(N, 3)` north, east, down (m/s; `GLPI`), NaN where unknown."""
    drone_deg: F64
    """`(N, 3)` the aircraft's yaw, pitch, roll (degrees; `ATTD`), NaN where unknown."""
    counts: dict[str, int]
    """Samples of every data key in the track, by `DEVC` name and key (`Camera/GPS5`)."""
    bad: list[tuple[int, str]] = field(default_factory=list)
    """`(payload number, message)` of the payloads that do not decode."""
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


@dataclass
class _Series:
    """One key of one device across the payloads."""

    device: str
    rows: list[F64] = field(default_factory=list)
    tsmp: list[int | None] = field(default_factory=list)
    stmp: list[float | None] = field(default_factory=list)
    fix: list[float] = field(default_factory=list)
    """GPS5: the stream's `GPSF` per payload (NaN without)."""


def _series(payloads: list[list[Stream] | None], key: str) -> _Series | None:
    """The first device's `key` in every payload (empty rows where absent)."""
    device: tuple[str, int] | None = None
    out: _Series | None = None
    for streams in payloads:
        found = None
        for stream in streams or []:
            values = stream.values.get(key)
            if values is None or values.shape[1] < FIELD_COUNTS[key]:
                continue
            if device is None:
                device = (stream.device, stream.device_id)
                out = _Series(stream.device)
            if (stream.device, stream.device_id) == device:
                found = stream
                break
        if out is None:
            continue
        if found is None:
            out.rows.append(np.zeros((0, FIELD_COUNTS[key])))
            out.tsmp.append(None)
            out.stmp.append(None)
            out.fix.append(np.nan)
            continue
        out.rows.append(found.values[key][:, : FIELD_COUNTS[key]])
        out.tsmp.append(found.tsmp)
        out.stmp.append(found.stmp_us)
        gpsf = found.values.get("GPSF")
        out.fix.append(float(gpsf[0, 0]) if gpsf is not None and gpsf.size else np.nan)
    if out is None:
        return None
    missing = len(payloads) - len(out.rows)  # payloads before the device's first
    for _ in range(missing):
        out.rows.insert(0, np.zeros((0, FIELD_COUNTS[key])))
        out.tsmp.insert(0, None)
        out.stmp.insert(0, None)
        out.fix.insert(0, np.nan)
    return out


def _times(series: _Series, key: str, starts: F64, durations: F64, notes: list[str]) -> F64:
    if key in TIMESTAMPED:
        clock = [rows[:, 0] for rows in series.rows]
        offset, rate, margin = clock_map(clock, starts, durations)
        notes.append(
            f"{key}: the {series.device} clock mapped onto the track's by "
            f"t = {offset:.3f} s + {rate:.5f} x (margin {margin * 1e3:.0f} ms)"
        )
        return offset + rate * np.concatenate(clock)
    counts = [len(rows) for rows in series.rows]
    return sample_times(starts, durations, counts, series.tsmp, series.stmp)


def decode_gpmf_track(
    buffer: npt.NDArray[np.uint8] | bytes,
    offsets: Sequence[int] | npt.NDArray[np.int64],
    sizes: Sequence[int] | npt.NDArray[np.int64],
    starts_s: npt.ArrayLike,
    durations_s: npt.ArrayLike,
) -> GpmfTelemetry:
    """The positions (and a drone's attitude) of a GPMF track's payloads (the bytes at
    `offsets`, `sizes` of `buffer`, at `starts_s` for `durations_s` on the track's
    timeline). Payloads that do not decode are listed in `bad`, not raised."""
    starts = np.asarray(starts_s, dtype=np.float64)
    durations = np.asarray(durations_s, dtype=np.float64)
    payloads: list[list[Stream] | None] = []
    bad: list[tuple[int, str]] = []
    notes: list[str] = []
    counts: dict[str, int] = {}
    for number, (offset, size) in enumerate(zip(offsets, sizes, strict=True), start=1):
        raw = bytes(buffer[int(offset) : int(offset) + int(size)])
        try:
            streams = decode_payload(raw)
        except (GpmfError, struct.error, ValueError) as error:
            bad.append((number, str(error)))
            payloads.append(None)
            continue
        payloads.append(streams)
        for stream in streams:
            for note in stream.notes:
                if note not in notes:
                    notes.append(note)
            for key, values in stream.values.items():
                name = f"{stream.device}/{key}" if stream.device else key
                counts[name] = counts.get(name, 0) + len(values)
    position = next(
        ((key, s) for key in POSITION_KEYS if (s := _series(payloads, key)) is not None), None
    )
    if position is None:
        empty = np.zeros(0)
        return GpmfTelemetry(
            "",
            "",
            empty,
            empty,
            empty,
            empty,
            np.zeros(0, bool),
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            counts,
            bad,
            notes,
        )
    key, series = position
    rows = np.concatenate(series.rows)
    times = _times(series, key, starts, durations, notes)
    n = len(rows)
    column = {"GLPI": 1, "GPRI": 1}.get(key, 0)  # the MAVLink records start with their time
    lat, lon, alt = rows[:, column], rows[:, column + 1], rows[:, column + 2]
    valid = np.isfinite(lat) & np.isfinite(lon) & ~((lat == 0) & (lon == 0))
    valid &= (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    if key == "GPS5":
        fix = np.concatenate(
            [np.full(len(r), f) for r, f in zip(series.rows, series.fix, strict=True)]
        )
        valid &= ~(fix < 2)  # GPSF 0: no lock; NaN: no GPSF, the fix is taken as good
    elif key == "GPS9":
        valid &= rows[:, 8] >= 2
    elif key == "GPRI":
        valid &= rows[:, 8] >= 2
    speed = np.full((n, 3), np.nan)
    if key == "GLPI":
        speed = rows[:, 5:8].copy()
    order = np.argsort(times, kind="stable")
    drone = _drone_attitude(payloads, starts, durations, times, notes)
    return GpmfTelemetry(
        key=key,
        device=series.device,
        time_s=times[order],
        latitude=np.where(valid, lat, np.nan)[order],
        longitude=np.where(valid, lon, np.nan)[order],
        altitude_m=np.where(valid, alt, np.nan)[order],
        location_valid=valid[order],
        speed_ned=speed[order],
        drone_deg=drone[order],
        counts=counts,
        bad=bad,
        notes=notes,
    )


def _drone_attitude(
    payloads: list[list[Stream] | None],
    starts: F64,
    durations: F64,
    times: F64,
    notes: list[str],
) -> F64:
    """`(N, 3)` yaw, pitch, roll (degrees) of the `ATTD` record nearest each time, within
    half the records' interval; NaN without."""
    out = np.full((len(times), 3), np.nan)
    series = _series(payloads, "ATTD")
    if series is None or not len(times):
        return out
    rows = np.concatenate(series.rows)
    if not len(rows):
        return out
    attd_times = _times(series, "ATTD", starts, durations, notes)
    order = np.argsort(attd_times)
    attd_times, rows = attd_times[order], rows[order]
    step = float(np.median(np.diff(attd_times))) if len(attd_times) > 1 else 1.0
    right = np.clip(np.searchsorted(attd_times, times), 0, len(attd_times) - 1)
    left = np.clip(right - 1, 0, len(attd_times) - 1)
    nearest = np.where(
        np.abs(times - attd_times[left]) <= np.abs(attd_times[right] - times), left, right
    )
    close = np.abs(attd_times[nearest] - times) <= 0.5 * step + 1e-6
    roll, pitch, yaw = (np.degrees(rows[nearest, k]) for k in (1, 2, 3))
    out[close] = np.column_stack([yaw, pitch, roll])[close]
    return out
