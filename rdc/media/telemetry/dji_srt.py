"""DJI SRT sidecars: the subtitle file a DJI drone writes beside each video.

An SRT file is a sequence of cues: a number, a timing line `HH:MM:SS,mmm --> HH:MM:SS,mmm`
and a payload of one or more lines. DJI's payloads come in four forms, all read here, and
the form is decided cue by cue (some files change form part-way):

- **1 Hz, `HOME`/`GPS` lines** (Mavic Pro, Phantom 3/4 early firmware):
  `HOME(lon,lat) date time`, `GPS(lon,lat,satellites) BAROMETER:height` (height above
  the take-off point, metres), `ISO:.. Shutter:..`;
- **`GPS(lat,lon,altitude)` lines** (Matrice 300, 1 Hz: a date line `2022.06.21 16:06:17`
  then `GPS(36.6146,-6.1120,0.0M) BAROMETER:0.3M`; Avata 2: `GPS(lat,lon,69.800)
  BAROMETER(91.2) HOME(lat,lon)`): latitude first, units glued to the numbers; the `GPS`
  triple's third value is an altitude (it has a unit or a decimal point, where the Mavic
  Pro's is an integer count of satellites), used when no barometer is given and not 0;
- **1 Hz, one line** (Phantom 4 Pro, Phantom 4 RTK, Inspire 2): `F/5.6, SS 400, ISO 100,
  EV 0, GPS (lon, lat, satellites), HOME (lon, lat, altitude m), D 698.70m, H 85.80m, H.S
  ..m/s, V.S ..m/s, F.PRY (pitch°, roll°, yaw°), G.PRY (pitch°, roll°, yaw°)`: `H` is the
  height above the home point, `F.PRY` the aircraft's attitude and `G.PRY` the gimbal's,
  the `HOME` and attitudes only on some models;
- **per frame, `<font>` and `[key : value]` fields** (Mavic 2, Mavic Air, Air 2S, Mini,
  Mavic 3, Avata...): `FrameCnt : n` or `SrtCnt : n`, a date line, then fields such as
  `[latitude : ..] [longtitude : ..]` (older firmware's spelling) or `[longitude: ..]`,
  `[altitude: ..]`, `[rel_alt: .. abs_alt: ..]`, `[focal_len : 280]` (35 mm equivalent
  focal length, some firmware x10), `[dzoom_ratio: ..]`, the gimbal's
  `[gb_yaw: .. gb_pitch: .. gb_roll: ..]` and the aircraft's `[Drone: Yaw:.. Pitch:..
  Roll:..]`.

A UTF-8 byte order mark, CRLF line ends, payloads over several lines and a cut last cue
(the file ends inside it) are handled. Heights and altitudes may carry a unit (`M`, `m`,
`ft`: feet are converted to metres), angles a `°`. The parenthesised forms write the
longitude first, but the Matrice's the latitude first; the order is checked against the
values of each form's cues (a coordinate beyond +-90 degrees is a longitude) and the one
used is said in the log. Altitudes: `abs_alt`, `altitude`, or the home point's altitude
plus `H` are absolute; `rel_alt`, `BAROMETER` and `H` without a home altitude are heights
above the take-off point (`SrtCues.altitude_reference`). Gimbal angles are DJI's: yaw from
north (clockwise), pitch from the horizontal (negative looks down), roll, in degrees.

One row per cue: a cue without a fix (`GPS(N/A,N/A,5)`, `[latitude: N/A]`, or latitude 0
with longitude 0) and a cue that gives the camera's settings but no position at all (a
Mavic Air filming indoors: `[iso : 100] [shutter : 1/240.0] ...` only) are kept, with
`location_valid` 0; a file of such cues only is a video without positions. A cue that does
not parse (a position field whose numbers do not read, a payload that is neither a
position nor the camera's settings, numbers out of range, a time going backwards) is
skipped with a warning naming it when few are bad; when more than half are, `RdcError`
names the file.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field, fields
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
#: Metres per foot.
FOOT_M = 0.3048

_TIME = r"(\d+):(\d\d):(\d\d)[,.](\d{1,3})"
_CUE = re.compile(
    r"(^[ \t]*(\d+)[ \t]*\n[ \t]*" + _TIME + r"[ \t]*-->[ \t]*" + _TIME + r"[^\n]*(?:\n|$))",
    re.MULTILINE,
)
"""A cue's number and timing lines: the whole, then the number and the start and end times
(hours, minutes, seconds, milliseconds); `_CUE.split(text)` gives 11 strings a cue."""
_NUMBER = r"[-+]?\d+(?:\.\d+)?"
_VALUE = r"(" + _NUMBER + r"|N/A)"
"""A number, or DJI's `N/A` (no value: no fix)."""
_UNIT = r"[ \t]*(M|m|ft|FT|Ft)?"
"""An optional length unit after a number, glued (`0.3M`) or not (`85.80 m`)."""
_KEY_VALUE = re.compile(r"([A-Za-z_]+)\s*:\s*(" + _NUMBER + r")")
_DRONE = re.compile(r"\[\s*Drone\s*:([^\]]*)\]", re.IGNORECASE)
_TRIPLE = r"\s*\(\s*" + _VALUE + r"\s*,\s*" + _VALUE + r"\s*(?:,\s*" + _VALUE + _UNIT + r"\s*)?\)"
"""`(a, b)` or `(a, b, c)` (`c` possibly with a unit: `19m`, `0.0M`); `N/A` for no value."""
_GPS = re.compile("GPS" + _TRIPLE)
_HOME = re.compile("HOME" + _TRIPLE)
_BAROMETER = re.compile(r"BAROMETER\s*[:(]\s*(" + _NUMBER + ")" + _UNIT)
_HEIGHT = re.compile(r"(?:^|[\s,])H\s+(" + _NUMBER + r")[ \t]*(m|M|ft|FT|Ft)\b")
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
_BRACKET_KEYS = re.compile(r"latitude|longt?itude|FrameCnt|SrtCnt")
_ONE_LINE_GPS = re.compile(r"GPS\s+\(")
_ALTITUDE_TRIPLE = re.compile(
    r"GPS\s*\([^)\n]*,[^)\n]*,\s*(?:[-+]?\d+\.\d+|" + _NUMBER + r"[ \t]*(?:M|m|ft|FT|Ft))\s*\)"
    r"|BAROMETER\s*:\s*" + _NUMBER + r"[ \t]*(?:M|m|ft|FT|Ft)\b"
)
"""The latitude-first form: its `GPS` triple's third value is an altitude (a unit or a
decimal point, where the Mavic Pro's is a satellite count), or its barometer has a unit."""
_POSITION_WORD = re.compile(r"GPS|latitude|longt?itude")
_CAMERA = re.compile(r"\biso\b.*\b(?:shutter|ss)\b|\b(?:shutter|ss)\b.*\biso\b", re.I | re.S)
"""The camera's settings (ISO and shutter), which every DJI cue gives."""

FORM_HOME_GPS = "1 Hz HOME/GPS lines"
FORM_LAT_GPS = "GPS(lat,lon,altitude) lines"
FORM_ONE_LINE = "1 Hz one line (GPS, D, H)"
FORM_BRACKETS = "per frame [key: value] fields"
FORM_CAMERA = "camera settings only"
FORMS = (FORM_HOME_GPS, FORM_LAT_GPS, FORM_ONE_LINE, FORM_BRACKETS, FORM_CAMERA)
"""The cue forms (`SrtCues.cue_form`); the first three are parenthesised `GPS (a, b)` forms."""
_HOME_GPS, _LAT_GPS, _ONE_LINE, _BRACKETS, _CAMERA_ONLY = range(len(FORMS))
_UNKNOWN = -1
_LATITUDE_FIRST = {_LAT_GPS: True, _HOME_GPS: False, _ONE_LINE: False}
"""Whether each parenthesised form writes the latitude first, when its values cannot tell."""


@dataclass
class SrtCues:
    """The cues of an SRT file that parsed, in file order (arrays of one value per cue)."""

    path: Path
    form: str
    """The file's form (`FORMS`), or its forms in order with their counts when it changes."""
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
    cue_form: list[str] = field(default_factory=list)
    """Each cue's form (`FORMS`)."""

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


def _metres(value: str | None, unit: str | None) -> float:
    """A length as written (`N/A` or None: NaN), in metres (`ft` converted)."""
    if value is None or value == "N/A":
        return np.nan
    return float(value) * (FOOT_M if unit is not None and unit.lower() == "ft" else 1.0)


@dataclass
class _Fields:
    """What the payloads hold, one value per cue (NaN or -1 where not given)."""

    n: int
    lat: F64 = field(init=False)
    lon: F64 = field(init=False)
    alt: F64 = field(init=False)
    relative: npt.NDArray[np.bool_] = field(init=False)
    no_fix: npt.NDArray[np.bool_] = field(init=False)
    """The position is written without a value (`N/A`)."""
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
        self.no_fix = np.zeros(n, dtype=bool)
        self.focal_tenfold = np.zeros(n, dtype=bool)
        self.gimbal = np.full((n, 3), np.nan)
        self.drone = np.full((n, 3), np.nan)
        self.frame_count = np.full(n, -1, dtype=np.int64)
        self.pair = np.full((n, 2), np.nan)

    def take(self, other: _Fields, rows: npt.NDArray[np.int64]) -> None:
        """Copy `other`'s values of the cues `rows` into these."""
        for f in fields(self):
            if f.name != "n":
                getattr(self, f.name)[rows] = getattr(other, f.name)[rows]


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
_WITH_UNIT = ("abs_alt", "rel_alt", "altitude")
_WANTED_PATTERNS = {
    key: re.compile(key + r"\s*:\s*" + _VALUE + (_UNIT if key in _WITH_UNIT else ""))
    for key in _WANTED
}
"""Altitudes may carry a unit (`m`, `ft`); the other values are read as numbers only."""


def _per_cue(
    text: str, payloads: list[str], starts: I64
) -> dict[str, tuple[I64, np.ndarray, np.ndarray]]:
    """`{key: (cue index, values as written, units as written)}` of the wanted keys in
    `text`, the first value of a key in a cue only; `payloads` are the cues' payloads,
    `starts` their offsets."""
    n = len(payloads)
    out = {}
    for key, pattern in _WANTED_PATTERNS.items():
        if key not in text:
            continue
        if key in _WITH_UNIT:
            found = np.array(pattern.findall(text), dtype=str).reshape(-1, 2)
            values, units = found[:, 0], found[:, 1]
        else:
            values = np.array(pattern.findall(text), dtype=str)
            units = np.full(len(values), "")
        counts = np.fromiter(map(str.count, payloads, repeat(key)), dtype=np.int64, count=n)
        if counts.max() <= 1 and len(values) == int(counts.sum()):
            # each cue names the key once at most, and with a value: the values in cue order
            out[key.lower()] = (np.flatnonzero(counts), values, units)
            continue
        positions = np.fromiter(
            (m.start() for m in pattern.finditer(text)), dtype=np.int64, count=len(values)
        )
        cue = np.searchsorted(starts, positions, side="right") - 1
        first = np.ones(len(cue), dtype=bool)
        first[1:] = cue[1:] != cue[:-1]
        keep = first & (cue >= 0) & (cue < n)
        out[key.lower()] = (cue[keep], values[keep], units[keep])
    return out


def _numbers(written: np.ndarray) -> F64:
    """Numbers as written, `N/A` as NaN."""
    try:
        return written.astype(np.float64)
    except ValueError:  # an N/A among them
        return np.where(written == "N/A", "nan", written).astype(np.float64)


def _bracket_fields(text: str, payloads: list[str], starts: I64) -> _Fields:
    n = len(payloads)
    f = _Fields(n)
    found = _per_cue(text, payloads, starts)

    def put(target: np.ndarray, key: str, column: int | None = None) -> None:
        if key not in found:
            return
        cues, written, units = found[key]
        numbers = _numbers(written)
        if key in _WITH_UNIT:
            numbers = np.where(np.char.lower(units) == "ft", numbers * FOOT_M, numbers)
        if column is None:
            target[cues] = numbers
        else:
            target[cues, column] = numbers

    for key, target in (("latitude", f.lat), ("longtitude", f.lon), ("longitude", f.lon)):
        put(target, key)
        if key in found:
            cues, written, _ = found[key]
            if "N/A" in text:
                f.no_fix[cues] |= written == "N/A"
    for key, relative in (("rel_alt", True), ("altitude", False), ("abs_alt", False)):
        if key in found:
            cues, _, _ = found[key]
            put(f.alt, key)
            f.relative[cues] = relative
    for column, key in enumerate(("gb_yaw", "gb_pitch", "gb_roll")):
        put(f.gimbal, key, column)
    put(f.focal, "focal_len")
    if "focal_len" in found:  # written as integers (no decimal point): 280 for 28 mm
        cues, written, _ = found["focal_len"]
        f.focal_tenfold[cues] = np.char.find(written.astype(str), ".") < 0
    put(f.zoom, "dzoom_ratio")
    for key in ("framecnt", "srtcnt"):
        if key in found:
            cues, written, _ = found[key]
            counts = _numbers(written)
            f.frame_count[cues] = np.where(np.isfinite(counts), counts, -1).astype(np.int64)
    if "Drone" in text or "drone" in text:
        for match in _DRONE.finditer(text):
            cue = int(np.searchsorted(starts, match.start(), side="right")) - 1
            inner = {k.lower(): float(v) for k, v in _KEY_VALUE.findall(match.group(1))}
            if 0 <= cue < n and np.isnan(f.drone[cue]).all():
                f.drone[cue] = [inner.get(k, np.nan) for k in ("yaw", "pitch", "roll")]
    return f


def _line_fields(payloads: list[str], rows: npt.NDArray[np.int64], forms: I64) -> _Fields:
    """The fields of the parenthesised forms' cues `rows` (the GPS pair as written)."""
    f = _Fields(len(payloads))
    for k in rows.tolist():
        payload = payloads[k]
        gps = _GPS.search(payload)
        gps_altitude = np.nan
        if gps is not None:
            a, b = gps.group(1), gps.group(2)
            if a == "N/A" or b == "N/A":
                f.no_fix[k] = True
            else:
                f.pair[k] = (float(a), float(b))
            if forms[k] == _LAT_GPS:  # the third value is an altitude, not satellites
                gps_altitude = _metres(gps.group(3), gps.group(4))
        home = _HOME.search(payload)
        home_alt = _metres(home.group(3), home.group(4)) if home is not None else np.nan
        barometer = _BAROMETER.search(payload)
        height = _HEIGHT.search(payload)
        if barometer is not None:
            f.alt[k], f.relative[k] = _metres(barometer.group(1), barometer.group(2)), True
        elif height is not None:
            f.alt[k], f.relative[k] = _metres(height.group(1), height.group(2)), True
            if np.isfinite(home_alt):
                f.alt[k], f.relative[k] = home_alt + f.alt[k], False
        elif np.isfinite(gps_altitude) and gps_altitude != 0.0:
            f.alt[k] = gps_altitude
        gimbal = _PRY["G.PRY"].search(payload)
        if gimbal is not None:
            pitch, roll, yaw = (float(gimbal.group(i)) for i in (1, 2, 3))
            f.gimbal[k] = (yaw, pitch, roll)
        aircraft = _PRY["F.PRY"].search(payload)
        if aircraft is not None:
            pitch, roll, yaw = (float(aircraft.group(i)) for i in (1, 2, 3))
            f.drone[k] = (yaw, pitch, roll)
    return f


def _form_of(payload: str) -> int:
    """The form of one cue's payload (`FORMS` index), `_UNKNOWN` for none of them."""
    if "[" in payload and _BRACKET_KEYS.search(payload):
        return _BRACKETS
    if "GPS" in payload and _ONE_LINE_GPS.search(payload):
        return _ONE_LINE
    if "GPS(" in payload or "BAROMETER" in payload or "HOME(" in payload:
        return _LAT_GPS if _ALTITUDE_TRIPLE.search(payload) else _HOME_GPS
    if "[" in payload or "FrameCnt" in payload or "SrtCnt" in payload:
        return _BRACKETS
    return _CAMERA_ONLY if _CAMERA.search(payload) else _UNKNOWN


def _cue_forms(text: str, payloads: list[str]) -> I64:
    """Each cue's form (`FORMS` index, `_UNKNOWN` for none)."""
    if "GPS" not in text and "BAROMETER" not in text and "HOME" not in text:
        # per-frame files (the long ones): a bracket is enough
        return np.fromiter(
            (_BRACKETS if "[" in p else _form_of(p) for p in payloads),
            dtype=np.int64,
            count=len(payloads),
        )
    return np.fromiter(map(_form_of, payloads), dtype=np.int64, count=len(payloads))


def _order_pairs(f: _Fields, forms: I64, notes: list[str]) -> None:
    """Decide the order of the parenthesised (a, b) pairs from each form's values; set lat,
    lon of its cues."""
    for form, latitude_first in _LATITUDE_FIRST.items():
        rows = np.flatnonzero(forms == form)
        if len(rows) == 0:
            continue
        pair = f.pair[rows]
        written = np.isfinite(pair).all(axis=1) & ~(pair == 0.0).all(axis=1)
        pairs = pair[written]
        name = f"{FORMS[form]}: GPS (a, b)"
        default = "latitude" if latitude_first else "longitude"
        if len(pairs):
            a_beyond = bool((np.abs(pairs[:, 0]) > 90).any())
            b_beyond = bool((np.abs(pairs[:, 1]) > 90).any())
            if b_beyond and not a_beyond:
                latitude_first = True
                notes.append(f"{name}: b goes beyond 90 degrees, so the latitude comes first")
            elif a_beyond:
                latitude_first = False
                notes.append(f"{name}: a goes beyond 90 degrees: the longitude comes first")
            else:
                notes.append(
                    f"{name}: the values cannot tell; the {default} first, as DJI writes this form"
                )
        lat, lon = (pair[:, 0], pair[:, 1]) if latitude_first else (pair[:, 1], pair[:, 0])
        f.lat[rows], f.lon[rows] = lat, lon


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


def _fields(text: str, payloads: list[str], offsets: I64, forms: I64, notes: list[str]) -> _Fields:
    """Every cue's fields, each read as its form says."""
    f = _Fields(len(payloads))
    brackets = np.flatnonzero(forms == _BRACKETS)
    if len(brackets):
        f.take(_bracket_fields(text, payloads, offsets), brackets)
    lines = np.flatnonzero(np.isin(forms, list(_LATITUDE_FIRST)))
    if len(lines):
        f.take(_line_fields(payloads, lines, forms), lines)
        _order_pairs(f, forms, notes)
    return f


def _description(forms: I64) -> str:
    """The form of the cues `forms`, or the forms in order with their counts."""
    shown = forms[(forms >= 0) & (forms != _CAMERA_ONLY)]
    if len(shown) == 0:
        return FORM_CAMERA
    order, first, counts = np.unique(shown, return_index=True, return_counts=True)
    if len(order) == 1:
        return FORMS[int(order[0])]
    parts = sorted(zip(first.tolist(), order.tolist(), counts.tolist(), strict=True))
    return ", then ".join(
        f"{FORMS[form]} ({count} cue{'s' if count > 1 else ''})" for _, form, count in parts
    )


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
    forms = _cue_forms(text, payloads)
    notes: list[str] = []
    f = _fields(text, payloads, offsets, forms, notes)
    parsed = np.isfinite(f.lat) & np.isfinite(f.lon)
    positioned = parsed | f.no_fix  # a position field, with values or N/A
    cut = None  # the last cue without a position after one with: the file ends inside it
    if n > 1 and not positioned[-1] and positioned[-2]:
        cut = int(number[-1])
    problems: dict[int, str] = {}
    camera_only = np.zeros(n, dtype=bool)  # the camera's settings, no position field at all
    for k in np.flatnonzero(~positioned[: n - 1] if cut is not None else ~positioned).tolist():
        payload = payloads[k]
        if _POSITION_WORD.search(payload):
            problems[k] = "its position does not parse"
        elif _CAMERA.search(payload):
            camera_only[k] = True
        else:
            problems[k] = "no position in it"
    usable = positioned | camera_only
    earlier = np.maximum.accumulate(np.where(usable, start, -np.inf))
    backwards = usable.copy()
    backwards[1:] &= start[1:] < earlier[:-1]
    backwards[0] = False
    no_fix = (f.lat == 0.0) & (f.lon == 0.0)
    out_of_range = parsed & ~no_fix & ~((np.abs(f.lat) <= 90) & (np.abs(f.lon) <= 180))
    for k in np.flatnonzero(usable & (end < start)).tolist():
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
    keep = usable.copy()
    keep[bad] = False
    _scale_focal(f, notes)
    lat, lon = f.lat[keep], f.lon[keep]
    valid = np.isfinite(lat) & np.isfinite(lon) & ~((lat == 0.0) & (lon == 0.0))
    lat[~valid], lon[~valid] = np.nan, np.nan
    without_fix = int((positioned[keep] & ~valid).sum())
    if without_fix:
        notes.append(
            f"{without_fix} cue{'s' if without_fix > 1 else ''} without a fix (N/A, or "
            "latitude and longitude 0): kept, location_valid 0"
        )
    without_position = int(camera_only[keep].sum())
    if without_position:
        notes.append(
            f"{without_position} cue{'s' if without_position > 1 else ''} with the camera's "
            "settings and no position: kept, location_valid 0"
        )
    relative = f.relative[keep]
    altitude = np.isfinite(f.alt[keep])
    if (relative & altitude).any():
        notes.append("altitudes are heights above the take-off point")
        if (~relative & altitude).any():
            notes.append("some cues give absolute altitudes, others heights above take-off")
    for note in notes:
        logger.info("%s: %s", path, note)
    kept_forms = forms[keep]
    return SrtCues(
        path=path,
        form=_description(kept_forms),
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
        altitude_reference="take-off" if (relative & altitude).any() else "absolute",
        notes=notes,
        cue_form=[FORMS[k] if k >= 0 else FORM_CAMERA for k in kept_forms.tolist()],
    )


def srt_for(video: Path) -> Path | None:
    """The SRT sidecar of `video` (`<stem>.SRT` or `<stem>.srt` beside it), or None."""
    for suffix in (".SRT", ".srt", ".Srt"):
        candidate = video.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None
