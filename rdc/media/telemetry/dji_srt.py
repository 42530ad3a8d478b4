"""DJI SRT sidecars: the subtitle file a DJI drone writes beside each video.

An SRT file is a sequence of cues: a number, a timing line `HH:MM:SS,mmm --> HH:MM:SS,mmm`
and a payload of one or more lines. DJI's payloads come in three forms, all read here:

- **1 Hz, `HOME`/`GPS` lines** (Mavic Pro, Phantom 3/4 early firmware):
  `HOME(lon,lat) date time`, `GPS(lon,lat,satellites) BAROMETER:height` (height above
  the take-off point, metres), `ISO:.. Shutter:..`;
- **1 Hz, one line** (Phantom 4 Pro, Phantom 4 RTK, Inspire 2): `F/5.6, SS 400, ISO 100,
  EV 0, GPS (lon, lat, satellites), HOME (lon, lat, altitude m), D 698.70m, H 85.80m, H.S
  ..m/s, V.S ..m/s, F.PRY (pitch°, roll°, yaw°), G.PRY (pitch°, roll°, yaw°)`: `H` is the
  height above the home point, `F.PRY` the aircraft's attitude and `G.PRY` the gimbal's,
  the `HOME` and attitudes only on some models;
- **per frame, `<font>` and `[key : value]` fields** (Mavic 2, Air 2S, Mini, Mavic 3,
  Avata...): `FrameCnt : n` or `SrtCnt : n`, a date line, then fields such as
  `[latitude : ..] [longtitude : ..]` (older firmware's spelling) or `[longitude: ..]`,
  `[altitude: ..]`, `[rel_alt: .. abs_alt: ..]`, `[focal_len : 280]` (35 mm equivalent
  focal length, some firmware x10), `[dzoom_ratio: ..]`, the gimbal's
  `[gb_yaw: .. gb_pitch: .. gb_roll: ..]` and the aircraft's `[Drone: Yaw:.. Pitch:..
  Roll:..]`.

A UTF-8 byte order mark, CRLF line ends, payloads over several lines and a cut last cue
(the file ends inside it) are handled. Latitude 0 with longitude 0 means no fix. The
parenthesised forms write the longitude first; the order is checked against the values
(a coordinate beyond +-90 degrees is a longitude) and the one used is said in the log.
Altitudes: `abs_alt`, `altitude`, or the home point's altitude plus `H` are absolute;
`rel_alt`, `BAROMETER` and `H` without a home altitude are heights above the take-off
point (`SrtCues.altitude_reference`). Gimbal angles are DJI's: yaw from north
(clockwise), pitch from the horizontal (negative looks down), roll, in degrees.

A cue that does not parse (no position where the file's form has one, numbers out of
range, a time going backwards) is skipped with a warning naming it when few are bad; when
more than half are, `RdcError` names the file.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from itertools import repeat
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError

logger = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

#: The share of bad cues above which a file is refused.
MAX_BAD_SHARE = 0.5

_TIME = r"(\d+):(\d\d):(\d\d)[,.](\d{1,3})"
_CUE = re.compile(
    r"(^[ \t]*(\d+)[ \t]*\n[ \t]*" + _TIME + r"[ \t]*-->[ \t]*" + _TIME + r"[^\n]*(?:\n|$))",
    re.MULTILINE,
)
"""A cue's number and timing lines: the whole, then the number and the start and end times
(hours, minutes, seconds, milliseconds); `_CUE.split(text)` gives 11 strings a cue."""
_NUMBER = r"[-+]?\d+(?:\.\d+)?"
_KEY_VALUE = re.compile(r"([A-Za-z_]+)\s*:\s*(" + _NUMBER + r")")
_DRONE = re.compile(r"\[\s*Drone\s*:([^\]]*)\]", re.IGNORECASE)
_TRIPLE = (
    r"\s*\(\s*(" + _NUMBER + r")\s*,\s*(" + _NUMBER + r")\s*(?:,\s*(" + _NUMBER + r")\s*m?\s*)?\)"
)
"""`(a, b)` or `(a, b, c)` (`c` possibly in metres, `19m`)."""
_GPS = re.compile("GPS" + _TRIPLE)
_HOME = re.compile("HOME" + _TRIPLE)
_BAROMETER = re.compile(r"BAROMETER\s*:\s*(" + _NUMBER + ")")
_HEIGHT = re.compile(r"(?:^|[\s,])H\s+(" + _NUMBER + r")\s*m\b")
_PRY = {
    name: re.compile(
        re.escape(name)
        + r"\s*\(\s*("
        + _NUMBER
        + r")\D{0,3}?,\s*("
        + _NUMBER
        + r")\D{0,3}?,\s*("
        + _NUMBER
        + r")"
    )
    for name in ("F.PRY", "G.PRY")
}

FORM_HOME_GPS = "1 Hz HOME/GPS lines"
FORM_ONE_LINE = "1 Hz one line (GPS, D, H)"
FORM_BRACKETS = "per frame [key: value] fields"


@dataclass
class SrtCues:
    """The cues of an SRT file that parsed, in file order (arrays of one value per cue)."""

    path: Path
    form: str
    number: I64
    """Each cue's number as written."""
    start_s: F64
    end_s: F64
    latitude: F64
    longitude: F64
    altitude_m: F64
    location_valid: npt.NDArray[np.bool_]
    gimbal_deg: F64
    """`(N, 3)` gimbal yaw, pitch, roll (NaN where not given)."""
    drone_deg: F64
    """`(N, 3)` aircraft yaw, pitch, roll (NaN where not given)."""
    focal_35mm: F64
    """Effective 35 mm equivalent focal length (digital zoom included), mm; NaN if not given."""
    frame_count: I64
    """`FrameCnt`/`SrtCnt` (-1 where not given)."""
    altitude_reference: str = "absolute"
    """`absolute`, or `take-off` (heights above the take-off point)."""
    notes: list[str] = field(default_factory=list)
    """What was decided while reading (order of the coordinates, focal length scale...)."""

    def __len__(self) -> int:
        return int(self.start_s.shape[0])

    @property
    def per_frame(self) -> bool:
        """Whether the cues are per frame (else about one a second, to be interpolated)."""
        if len(self) < 2:
            return bool(len(self) and self.end_s[0] - self.start_s[0] < 0.5)
        return bool(np.median(np.diff(self.start_s)) < 0.5)


def _ints(values: list[str]) -> I64:
    """Decimal integers (as the cue regex matched them) parsed at once."""
    return np.fromstring(" ".join(values), dtype=np.int64, sep=" ")


def _seconds(h: list[str], m: list[str], s: list[str], ms: list[str]) -> F64:
    """Times of `HH:MM:SS,mmm` fields (milliseconds with 1 to 3 digits: `,5` is 500 ms)."""
    digits = np.fromiter(map(len, ms), dtype=np.int64, count=len(ms))
    fraction = _ints(ms) * 10.0 ** (3 - digits) / 1000.0
    return _ints(h) * 3600.0 + _ints(m) * 60.0 + _ints(s) + fraction


def read_text(path: Path) -> str:
    """The file's text: UTF-8 (a BOM dropped), Latin-1 if it is not UTF-8; LF line ends."""
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise RdcError(f"cannot read the SRT file: {error}", path=path) from error
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.replace("\r\n", "\n").replace("\r", "\n")


@dataclass
class _Fields:
    """What the payloads hold, one value per cue (NaN or -1 where not given)."""

    n: int
    lat: F64 = field(init=False)
    lon: F64 = field(init=False)
    alt: F64 = field(init=False)
    relative: npt.NDArray[np.bool_] = field(init=False)
    gimbal: F64 = field(init=False)
    drone: F64 = field(init=False)
    focal: F64 = field(init=False)
    focal_tenfold: npt.NDArray[np.bool_] = field(init=False)
    """The focal length is written as an integer (no decimal point)."""
    zoom: F64 = field(init=False)
    frame_count: I64 = field(init=False)
    pair: F64 = field(init=False)
    """`(N, 2)` the parenthesised GPS values as written (order decided later)."""

    def __post_init__(self) -> None:
        n = self.n
        for name in ("lat", "lon", "alt", "focal", "zoom"):
            setattr(self, name, np.full(n, np.nan))
        self.relative = np.zeros(n, dtype=bool)
        self.focal_tenfold = np.zeros(n, dtype=bool)
        self.gimbal = np.full((n, 3), np.nan)
        self.drone = np.full((n, 3), np.nan)
        self.frame_count = np.full(n, -1, dtype=np.int64)
        self.pair = np.full((n, 2), np.nan)


_WANTED = (
    "latitude",
    "longtitude",
    "longitude",
    "abs_alt",
    "rel_alt",
    "altitude",
    "gb_yaw",
    "gb_pitch",
    "gb_roll",
    "focal_len",
    "dzoom_ratio",
    "FrameCnt",
    "SrtCnt",
)
"""The keys read from the per-frame form (one regular expression each: a literal prefix
lets the regex engine skip through the text, several times faster than one alternation)."""
_WANTED_PATTERNS = {key: re.compile(key + r"\s*:\s*(" + _NUMBER + ")") for key in _WANTED}


def _per_cue(text: str, payloads: list[str], starts: I64) -> dict[str, tuple[I64, np.ndarray]]:
    """`{key: (cue index, values as written)}` of the wanted keys in `text`, the first value
    of a key in a cue only; `payloads` are the cues' payloads, `starts` their offsets."""
    n = len(payloads)
    out = {}
    for key, pattern in _WANTED_PATTERNS.items():
        if key not in text:
            continue
        values = np.array(pattern.findall(text))
        counts = np.fromiter(map(str.count, payloads, repeat(key)), dtype=np.int64, count=n)
        if counts.max() <= 1 and len(values) == int(counts.sum()):
            # each cue names the key once at most, and with a value: the values in cue order
            out[key.lower()] = (np.flatnonzero(counts), values)
            continue
        positions = np.fromiter(
            (m.start() for m in pattern.finditer(text)), dtype=np.int64, count=len(values)
        )
        cue = np.searchsorted(starts, positions, side="right") - 1
        first = np.ones(len(cue), dtype=bool)
        first[1:] = cue[1:] != cue[:-1]
        keep = first & (cue >= 0) & (cue < n)
        out[key.lower()] = (cue[keep], values[keep])
    return out


def _bracket_fields(text: str, payloads: list[str], starts: I64) -> _Fields:
    n = len(payloads)
    f = _Fields(n)
    found = _per_cue(text, payloads, starts)

    def put(target: np.ndarray, key: str, column: int | None = None) -> None:
        if key not in found:
            return
        cues, written = found[key]
        numbers = written.astype(np.float64)
        if column is None:
            target[cues] = numbers
        else:
            target[cues, column] = numbers

    put(f.lat, "latitude")
    put(f.lon, "longtitude")
    put(f.lon, "longitude")
    for key, relative in (("rel_alt", True), ("altitude", False), ("abs_alt", False)):
        if key in found:
            cues, _ = found[key]
            put(f.alt, key)
            f.relative[cues] = relative
    for column, key in enumerate(("gb_yaw", "gb_pitch", "gb_roll")):
        put(f.gimbal, key, column)
    put(f.focal, "focal_len")
    if "focal_len" in found:  # written as integers (no decimal point): 280 for 28 mm
        cues, written = found["focal_len"]
        f.focal_tenfold[cues] = np.char.find(written.astype(str), ".") < 0
    put(f.zoom, "dzoom_ratio")
    for key in ("framecnt", "srtcnt"):
        if key in found:
            cues, written = found[key]
            f.frame_count[cues] = written.astype(np.float64).astype(np.int64)
    if "Drone" in text or "drone" in text:
        for match in _DRONE.finditer(text):
            cue = int(np.searchsorted(starts, match.start(), side="right")) - 1
            inner = {k.lower(): float(v) for k, v in _KEY_VALUE.findall(match.group(1))}
            if 0 <= cue < n and np.isnan(f.drone[cue]).all():
                f.drone[cue] = [inner.get(k, np.nan) for k in ("yaw", "pitch", "roll")]
    return f


def _line_fields(payloads: list[str]) -> _Fields:
    f = _Fields(len(payloads))
    for k, payload in enumerate(payloads):
        gps = _GPS.search(payload)
        if gps is None:
            continue
        f.pair[k] = (float(gps.group(1)), float(gps.group(2)))
        home = _HOME.search(payload)
        home_alt = float(home.group(3)) if home is not None and home.group(3) else np.nan
        barometer = _BAROMETER.search(payload)
        height = _HEIGHT.search(payload)
        if barometer is not None:
            f.alt[k], f.relative[k] = float(barometer.group(1)), True
        elif height is not None:
            f.alt[k], f.relative[k] = float(height.group(1)), True
            if np.isfinite(home_alt):
                f.alt[k], f.relative[k] = home_alt + f.alt[k], False
        gimbal = _PRY["G.PRY"].search(payload)
        if gimbal is not None:
            pitch, roll, yaw = (float(gimbal.group(i)) for i in (1, 2, 3))
            f.gimbal[k] = (yaw, pitch, roll)
        aircraft = _PRY["F.PRY"].search(payload)
        if aircraft is not None:
            pitch, roll, yaw = (float(aircraft.group(i)) for i in (1, 2, 3))
            f.drone[k] = (yaw, pitch, roll)
    return f


def _form(payloads: list[str]) -> str:
    sample = "\n".join(payloads[:20])
    if "[" in sample and re.search(r"latitude|longt?itude|FrameCnt|SrtCnt", sample):
        return FORM_BRACKETS
    if "BAROMETER" in sample or re.search(r"GPS\(", sample):
        return FORM_HOME_GPS
    if _GPS.search(sample):
        return FORM_ONE_LINE
    return FORM_BRACKETS if "[" in sample else FORM_ONE_LINE


def _order_pairs(f: _Fields, notes: list[str]) -> None:
    """Decide the order of the parenthesised (a, b) pairs from the values; set lat, lon."""
    written = np.isfinite(f.pair).all(axis=1) & ~(f.pair == 0.0).all(axis=1)
    pairs = f.pair[written]
    longitude_first = True
    if len(pairs):
        a_beyond = bool((np.abs(pairs[:, 0]) > 90).any())
        b_beyond = bool((np.abs(pairs[:, 1]) > 90).any())
        if b_beyond and not a_beyond:
            longitude_first = False
            notes.append("GPS (a, b): b goes beyond 90 degrees, so the latitude comes first")
        elif a_beyond:
            notes.append("GPS (a, b): a goes beyond 90 degrees: the longitude comes first")
        else:
            notes.append(
                "GPS (a, b): the values cannot tell; the longitude first, as DJI writes this form"
            )
    lon, lat = (f.pair[:, 0], f.pair[:, 1]) if longitude_first else (f.pair[:, 1], f.pair[:, 0])
    f.lat, f.lon = lat.copy(), lon.copy()


def _scale_focal(f: _Fields, notes: list[str]) -> None:
    """Focal lengths written x10 (integers of 100 or more, e.g. 280 for 28 mm) scaled back;
    the digital zoom applied (a ratio written x10000 scaled back too)."""
    written = np.isfinite(f.focal)
    if not written.any():
        return
    if (f.focal_tenfold[written] & (f.focal[written] >= 100)).all():
        notes.append("focal_len written x10 (an integer of 100 or more): divided by 10")
        f.focal = f.focal / 10.0
    zoom = np.where(np.isfinite(f.zoom) & (f.zoom > 0), f.zoom, 1.0)
    zoom = np.where(zoom >= 100, zoom / 10000.0, zoom)
    f.focal = f.focal * zoom


def _names(numbers: list[int]) -> str:
    shown = ", ".join(str(n) for n in numbers[:8])
    return shown + (f" and {len(numbers) - 8} more" if len(numbers) > 8 else "")


def read_srt(path: Path | str) -> SrtCues:
    """Read a DJI SRT file (module docstring). Raises `RdcError` naming the file when it
    has no cue, or mostly bad cues."""
    path = Path(path)
    text = read_text(path)
    parts = _CUE.split(text)  # text before, then per cue: header, its 9 groups, payload
    n = (len(parts) - 1) // 11
    if n == 0:
        raise RdcError(
            "no subtitle cue (a number, then a line 'HH:MM:SS,mmm --> HH:MM:SS,mmm')",
            path=path,
            fix="give the .SRT file the drone wrote beside the video, unedited",
        )
    number = _ints(parts[2::11])
    start = _seconds(parts[3::11], parts[4::11], parts[5::11], parts[6::11])
    end = _seconds(parts[7::11], parts[8::11], parts[9::11], parts[10::11])
    payloads = parts[11::11]
    header_length = np.fromiter(map(len, parts[1::11]), dtype=np.int64, count=n)
    payload_length = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    offsets = len(parts[0]) + np.cumsum(header_length) + np.cumsum(payload_length) - payload_length
    form = _form(payloads[:20])
    notes: list[str] = []
    if form == FORM_BRACKETS:
        f = _bracket_fields(text, payloads, offsets)
    else:
        f = _line_fields(payloads)
        _order_pairs(f, notes)
    parsed = np.isfinite(f.lat) & np.isfinite(f.lon)
    cut = None  # the last cue without a position after one with: the file ends inside it
    if n > 1 and not parsed[-1] and parsed[-2]:
        cut = int(number[-1])
    problems: dict[int, str] = {}
    for k in np.flatnonzero(~parsed[: n - 1] if cut is not None else ~parsed).tolist():
        problems[k] = "no position in it"
    earlier = np.maximum.accumulate(np.where(parsed, start, -np.inf))
    backwards = parsed.copy()
    backwards[1:] &= start[1:] < earlier[:-1]
    backwards[0] = False
    no_fix = (f.lat == 0.0) & (f.lon == 0.0)
    out_of_range = parsed & ~no_fix & ~((np.abs(f.lat) <= 90) & (np.abs(f.lon) <= 180))
    for k in np.flatnonzero(parsed & (end < start)).tolist():
        problems.setdefault(k, "its end is before its start")
    for k in np.flatnonzero(backwards).tolist():
        problems.setdefault(k, "it starts before the previous cue")
    for k in np.flatnonzero(out_of_range).tolist():
        problems.setdefault(k, f"latitude {f.lat[k]} or longitude {f.lon[k]} out of range")
    total = n - (cut is not None)
    if cut is not None:
        logger.warning("%s: cue %d is cut (the file ends inside it): left out", path, cut)
    bad = sorted(problems)
    if bad and len(bad) > MAX_BAD_SHARE * total:
        raise RdcError(
            f"{len(bad)} of {total} cues do not parse as DJI telemetry (first: cue "
            f"{number[bad[0]]}, {problems[bad[0]]})",
            path=path,
            fix="give the .SRT file the drone wrote beside the video, unedited; or remove it "
            "(the video then has no telemetry)",
        )
    if bad:
        logger.warning(
            "%s: %d bad cue%s skipped: %s (%s)",
            path,
            len(bad),
            "s" if len(bad) > 1 else "",
            _names([int(number[k]) for k in bad]),
            problems[bad[0]],
        )
    keep = parsed.copy()
    keep[bad] = False
    _scale_focal(f, notes)
    relative = bool(f.relative[keep].any())
    if relative:
        notes.append("altitudes are heights above the take-off point")
    for note in notes:
        logger.info("%s: %s", path, note)
    lat, lon = f.lat[keep], f.lon[keep]
    valid = ~((lat == 0.0) & (lon == 0.0))
    lat[~valid], lon[~valid] = np.nan, np.nan
    return SrtCues(
        path=path,
        form=form,
        number=number[keep],
        start_s=start[keep],
        end_s=end[keep],
        latitude=lat,
        longitude=lon,
        altitude_m=f.alt[keep],
        location_valid=valid,
        gimbal_deg=f.gimbal[keep],
        drone_deg=f.drone[keep],
        focal_35mm=f.focal[keep],
        frame_count=f.frame_count[keep],
        altitude_reference="take-off" if relative else "absolute",
        notes=notes,
    )


def srt_for(video: Path) -> Path | None:
    """The SRT sidecar of `video` (`<stem>.SRT` or `<stem>.srt` beside it), or None."""
    for suffix in (".SRT", ".srt", ".Srt"):
        candidate = video.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None
