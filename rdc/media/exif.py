"""What a picture's EXIF says (GPS position, focal length, size), and a JPEG's GPS written.

Read with Pillow. Unreadable or inconsistent EXIF never stops the pipeline: the
picture is used without GPS (or focal length) and `ExifInfo.problem` says why,
so that the caller can list such pictures in one warning.

Written (`set_gps`, `write_gps`): the GPS position tags of a JPEG, every other byte of the
file kept. The JPEG's segments are walked up to its image data, which is never decoded
nor re-encoded; in its EXIF (APP1) segment a new GPS IFD is appended at the end of the
TIFF data and IFD0's `GPSInfo` entry pointed at it (IFD0 itself copied to the end, one
entry longer, when it had none), so that every other tag, the maker notes and the
thumbnail stay where they were, byte for byte. The old GPS IFD's other tags (time stamp,
direction, ...) are kept in the new one. A JPEG without EXIF gets a new APP1 segment
holding only the GPS IFD, after its JFIF segment. Positions are written as degrees,
minutes and seconds to 1e-6 arcsecond (31 µm) and altitudes to 0.1 mm
(`gps_tags`, also the synthetic pictures' EXIF).
"""

from __future__ import annotations

import io
import logging
import math
import shutil
import struct
import warnings
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from PIL import ExifTags, Image, TiffTags
from PIL.TiffImagePlugin import IFDRational, ImageFileDirectory_v2

from rdc.errors import RdcError
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)

_GPS_LATITUDE_REF = 1
_GPS_LATITUDE = 2
_GPS_LONGITUDE_REF = 3
_GPS_LONGITUDE = 4
_GPS_ALTITUDE_REF = 5
_GPS_ALTITUDE = 6
_FOCAL_LENGTH = 0x920A
_FOCAL_35MM = 0xA405
_FOCAL_PLANE_X_RESOLUTION = 0xA20E
_FOCAL_PLANE_UNIT = 0xA210
_MM_PER_UNIT = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # inch, cm, mm, micrometre
#: Width of a 35 mm film frame, mm: `FocalLengthIn35mmFilm` is relative to it.
FILM_35MM_WIDTH_MM = 36.0


@dataclass(frozen=True)
class ExifInfo:
    """EXIF facts of one picture. Angles in degrees (WGS84), altitude and focal in metres / mm.

    Attributes:
        width, height: pixel size of the image as stored (EXIF orientation is not applied).
        latitude, longitude, altitude: GPS position, None when absent or unreadable.
        focal_mm: `FocalLength`, millimetres.
        focal_35mm: `FocalLengthIn35mmFilm`, millimetres.
        focal_plane_mm_per_px: sensor pixel pitch from `FocalPlaneXResolution`, mm per pixel.
        problem: why (some of) the EXIF could not be read, None when all was fine.
    """

    width: int
    height: int
    latitude: float | None = None
    longitude: float | None = None
    altitude: float | None = None
    focal_mm: float | None = None
    focal_35mm: float | None = None
    focal_plane_mm_per_px: float | None = None
    problem: str | None = None

    @property
    def has_gps(self) -> bool:
        return self.latitude is not None and self.longitude is not None

    def focal_px(self) -> float | None:
        """Focal length in pixels from the 35 mm equivalent, else from the focal plane
        resolution; None when EXIF tells neither."""
        side = max(self.width, self.height)
        if self.focal_35mm:
            return self.focal_35mm / FILM_35MM_WIDTH_MM * side
        if self.focal_mm and self.focal_plane_mm_per_px:
            return self.focal_mm / self.focal_plane_mm_per_px
        return None


def _number(value: Any) -> float:
    """A float from an EXIF rational, int or (numerator, denominator) pair."""
    if isinstance(value, tuple) and len(value) == 2:
        return float(value[0]) / float(value[1])
    result = float(value)
    if not math.isfinite(result):
        raise ValueError(f"not a finite number: {value!r}")
    return result


def _degrees(value: Any, ref: Any, negative: str) -> float:
    """Decimal degrees from EXIF (degrees, minutes, seconds) and its N/S or E/W reference."""
    if isinstance(value, tuple | list) and len(value) == 3:
        d, m, s = (_number(v) for v in value)
        degrees = d + m / 60.0 + s / 3600.0
    else:
        degrees = _number(value)
    if isinstance(ref, bytes):
        ref = ref.decode("ascii", errors="replace")
    if str(ref).strip().upper().startswith(negative):
        degrees = -degrees
    return degrees


def _gps(gps: dict[int, Any]) -> tuple[float, float, float | None]:
    """(latitude, longitude, altitude) from a GPS IFD; `ValueError`/`KeyError` when malformed."""
    latitude = _degrees(gps[_GPS_LATITUDE], gps.get(_GPS_LATITUDE_REF, "N"), "S")
    longitude = _degrees(gps[_GPS_LONGITUDE], gps.get(_GPS_LONGITUDE_REF, "E"), "W")
    if not (-90.0 <= latitude <= 90.0 and -360.0 <= longitude <= 360.0):
        raise ValueError(f"latitude {latitude} or longitude {longitude} out of range")
    altitude = None
    if _GPS_ALTITUDE in gps:
        altitude = _number(gps[_GPS_ALTITUDE])
        ref = gps.get(_GPS_ALTITUDE_REF, 0)
        if isinstance(ref, bytes):
            ref = ref[0] if ref else 0
        if int(ref) == 1:
            altitude = -altitude
    return latitude, longitude, altitude


def read_exif(path: Path | str) -> ExifInfo:
    """Read the EXIF of `path` (JPEG, PNG, TIFF-based RAW). Never raises for bad EXIF.

    Raises `OSError` (from Pillow) only when the file is not an image at all; a
    missing GPS block is not a problem, a malformed one is (reported in `problem`).
    """
    path = Path(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # Pillow warns on odd EXIF; `problem` reports it
        with Image.open(path) as image:
            width, height = image.size
            raw_exif = image.info.get("exif", b"")
            try:
                exif = image.getexif()
                gps_ifd = dict(exif.get_ifd(ExifTags.IFD.GPSInfo))
                sub_ifd = dict(exif.get_ifd(ExifTags.IFD.Exif))
            except Exception as error:  # Pillow raises many kinds on corrupt EXIF
                return ExifInfo(
                    width, height, problem=f"unreadable EXIF ({type(error).__name__}: {error})"
                )
    values: dict[str, Any] = {}
    problems: list[str] = []
    header = raw_exif[6:8] if raw_exif.startswith(b"Exif") else raw_exif[:2]
    if raw_exif and header not in (b"II", b"MM"):
        problems.append("an EXIF block that is not TIFF data (corrupt)")
    problems += [
        f"EXIF warning: {w.message}"
        for w in caught
        if any(word in str(w.message) for word in ("Corrupt", "Truncated", "corrupt"))
    ]
    if gps_ifd and (_GPS_LATITUDE in gps_ifd or _GPS_LONGITUDE in gps_ifd):
        try:
            values["latitude"], values["longitude"], values["altitude"] = _gps(gps_ifd)
        except (ValueError, KeyError, TypeError, ZeroDivisionError, IndexError) as error:
            problems.append(f"unreadable GPS ({type(error).__name__}: {error})")
    try:
        if _FOCAL_LENGTH in sub_ifd:
            values["focal_mm"] = _number(sub_ifd[_FOCAL_LENGTH]) or None
        if _FOCAL_35MM in sub_ifd:
            values["focal_35mm"] = _number(sub_ifd[_FOCAL_35MM]) or None
        if _FOCAL_PLANE_X_RESOLUTION in sub_ifd:
            per_unit = _number(sub_ifd[_FOCAL_PLANE_X_RESOLUTION])
            unit_mm = _MM_PER_UNIT.get(int(sub_ifd.get(_FOCAL_PLANE_UNIT, 2)))
            if per_unit > 0 and unit_mm is not None:
                values["focal_plane_mm_per_px"] = unit_mm / per_unit
    except (ValueError, TypeError, ZeroDivisionError) as error:
        problems.append(f"unreadable focal length ({type(error).__name__}: {error})")
    return ExifInfo(width, height, problem="; ".join(problems) or None, **values)


# --------------------------------------------------------------------------- GPS written

_GPS_VERSION = 0
_GPS_INFO_TAG = int(ExifTags.IFD.GPSInfo)
_POSITION_TAGS = (
    _GPS_LATITUDE_REF,
    _GPS_LATITUDE,
    _GPS_LONGITUDE_REF,
    _GPS_LONGITUDE,
    _GPS_ALTITUDE_REF,
    _GPS_ALTITUDE,
)
#: Resolution of the written seconds of arc (1e-6", about 3e-5 m) and altitude (0.1 mm).
SECONDS_DENOMINATOR = 10**6
ALTITUDE_DENOMINATOR = 10**4
_RATIONAL_MAX = 2**32 - 1
_SOS, _APP0, _APP1 = 0xDA, 0xE0, 0xE1
_EXIF_HEADER = b"Exif\x00\x00"
_SEGMENT_MAX = 0xFFFF - 2  # an APP segment's payload, its length field aside
_TYPE_LONG = 4
_JPEG_FIX = "give a JPEG file (the GPS is written only into JPEG pictures)"


def _dms(degrees: float) -> tuple[IFDRational, IFDRational, IFDRational]:
    """`abs(degrees)` as whole degrees, whole minutes and seconds to 1e-6 arcsecond, the
    rounding carried into the minutes and degrees (never 60 seconds)."""
    units = round(abs(degrees) * 3600 * SECONDS_DENOMINATOR)  # millionths of an arcsecond
    per_minute = 60 * SECONDS_DENOMINATOR
    whole, rest = divmod(units, 60 * per_minute)
    minutes, seconds = divmod(rest, per_minute)
    return (
        IFDRational(whole, 1),
        IFDRational(minutes, 1),
        IFDRational(Fraction(seconds, SECONDS_DENOMINATOR)),
    )


def _altitude(metres: float) -> IFDRational:
    """`abs(metres)` as a rational to 0.1 mm (coarser where it would not fit 32 bits)."""
    denominator = ALTITUDE_DENOMINATOR
    while denominator > 1 and round(abs(metres) * denominator) > _RATIONAL_MAX:
        denominator //= 10
    return IFDRational(Fraction(round(abs(metres) * denominator), denominator))


def gps_tags(latitude: float, longitude: float, altitude: float | None = None) -> dict[int, Any]:
    """The GPS IFD's position tags (`{tag: value}`, Pillow's types) of a WGS84 position in
    degrees (north and east positive) and an altitude in metres (negative below the
    reference), or without altitude tags when it is None. Raises `ValueError` for a
    position off the globe or a number that is not finite."""
    values = [latitude, longitude] + ([] if altitude is None else [altitude])
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"not finite: latitude {latitude}, longitude {longitude}, {altitude=}")
    if not (-90.0 <= latitude <= 90.0 and -180.0 <= longitude <= 180.0):
        raise ValueError(f"latitude {latitude} or longitude {longitude} is off the globe")
    tags: dict[int, Any] = {
        _GPS_LATITUDE_REF: "N" if latitude >= 0 else "S",
        _GPS_LATITUDE: _dms(latitude),
        _GPS_LONGITUDE_REF: "E" if longitude >= 0 else "W",
        _GPS_LONGITUDE: _dms(longitude),
    }
    if altitude is not None:
        tags[_GPS_ALTITUDE_REF] = 0 if altitude >= 0 else 1
        tags[_GPS_ALTITUDE] = _altitude(altitude)
    return tags


@dataclass(frozen=True)
class _Segment:
    marker: int
    start: int
    """Offset of its 0xFF marker byte in the file."""
    end: int
    """Offset just after it."""


def _segments(data: bytes, path: Path | None) -> list[_Segment]:
    """The JPEG's marker segments before its first scan (SOS excluded)."""
    if data[:2] != b"\xff\xd8":
        raise RdcError("not a JPEG file (no SOI marker)", path=path, fix=_JPEG_FIX)
    found: list[_Segment] = []
    at = 2
    while True:
        if at + 4 > len(data) or data[at] != 0xFF:
            raise RdcError(f"a corrupt JPEG file: no marker at byte {at}", path=path, fix=_JPEG_FIX)
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker == _SOS:
            return found
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # no length
            at += 2
            continue
        (length,) = struct.unpack(">H", data[at + 2 : at + 4])
        end = at + 2 + length
        if length < 2 or end > len(data):
            raise RdcError(
                f"a corrupt JPEG file: the segment at byte {at} runs past its end",
                path=path,
                fix=_JPEG_FIX,
            )
        found.append(_Segment(marker, at, end))
        at = end


def _new_exif_block(tags: dict[int, Any]) -> bytes:
    """`Exif\\0\\0` and a TIFF block holding only a GPS IFD with `tags`."""
    exif = Image.Exif()
    gps = exif.get_ifd(_GPS_INFO_TAG)
    gps[_GPS_VERSION] = b"\x02\x03\x00\x00"
    gps.update(tags)
    return exif.tobytes()


def _gps_ifd(tiff: bytes, offset: int | None) -> ImageFileDirectory_v2:
    """The GPS IFD at `offset` of `tiff` (an empty one for None), read with Pillow."""
    ifd = ImageFileDirectory_v2(ifh=tiff[:8], group=_GPS_INFO_TAG)
    if offset is None:
        return ifd
    damaged = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # Pillow warns on corrupt EXIF
        try:
            stream = io.BytesIO(tiff)
            stream.seek(offset)
            ifd.load(stream)
            for tag in list(ifd):
                ifd[tag]  # decoded now: Pillow writes only the tags it has decoded
        except Exception:  # or raises, of many kinds
            damaged = True
    if damaged or caught:  # none of a damaged GPS IFD's tags is carried over
        logger.debug("a damaged GPS IFD replaced (%s)", caught[0].message if caught else "")
        return ImageFileDirectory_v2(ifh=tiff[:8], group=_GPS_INFO_TAG)
    return ifd


def _with_gps(tiff: bytes, tags: dict[int, Any], path: Path | None) -> bytes:
    """`tiff` (a TIFF block: header, IFD0, ...) with a new GPS IFD appended: the old one's
    other tags and `tags`; IFD0's GPSInfo entry points at it (module docstring)."""
    order = {b"II": "<", b"MM": ">"}.get(tiff[:2])
    if order is None or len(tiff) < 8:
        raise RdcError("its EXIF block is not TIFF data (corrupt)", path=path, fix=_JPEG_FIX)
    (ifd0,) = struct.unpack(order + "I", tiff[4:8])
    if ifd0 + 2 > len(tiff):
        raise RdcError("its EXIF block's IFD0 is out of bounds (corrupt)", path=path)
    (count,) = struct.unpack(order + "H", tiff[ifd0 : ifd0 + 2])
    entries_end = ifd0 + 2 + 12 * count
    if entries_end + 4 > len(tiff):
        raise RdcError("its EXIF block's IFD0 is out of bounds (corrupt)", path=path)
    entries = [tiff[ifd0 + 2 + 12 * k : ifd0 + 14 + 12 * k] for k in range(count)]
    tags_of = [struct.unpack(order + "H", entry[:2])[0] for entry in entries]
    gps_entry = tags_of.index(_GPS_INFO_TAG) if _GPS_INFO_TAG in tags_of else None
    old_offset = None
    if gps_entry is not None:
        (old_offset,) = struct.unpack(order + "I", entries[gps_entry][8:12])
        if old_offset + 2 > len(tiff):
            old_offset = None
    ifd = _gps_ifd(tiff, old_offset)
    for tag in _POSITION_TAGS:
        if tag in ifd:
            del ifd[tag]
    if _GPS_VERSION not in ifd:
        ifd[_GPS_VERSION] = b"\x02\x03\x00\x00"
    for tag, value in tags.items():
        ifd[tag] = value
        kind = TiffTags.lookup(tag, _GPS_INFO_TAG).type
        if kind is not None:  # every position tag has its type in Pillow's table
            ifd.tagtype[tag] = kind
    out = bytearray(tiff)
    if len(out) % 2:
        out += b"\x00"  # IFDs start on a word boundary
    if gps_entry is not None:
        gps_offset = len(out)
        at = ifd0 + 2 + 12 * gps_entry + 8
        out[at : at + 4] = struct.pack(order + "I", gps_offset)
    else:  # IFD0 copied to the end with one more entry, then the GPS IFD
        new_ifd0 = len(out)
        gps_offset = new_ifd0 + 2 + 12 * (count + 1) + 4
        entry = struct.pack(order + "HHII", _GPS_INFO_TAG, _TYPE_LONG, 1, gps_offset)
        merged = sorted([*zip(tags_of, entries, strict=True), (_GPS_INFO_TAG, entry)])
        out += struct.pack(order + "H", count + 1)
        out += b"".join(raw for _, raw in merged)
        out += tiff[entries_end : entries_end + 4]  # the next IFD (the thumbnail's)
        out[4:8] = struct.pack(order + "I", new_ifd0)
    out += ifd.tobytes(gps_offset)
    return bytes(out)


def set_gps(
    jpeg: bytes,
    latitude: float,
    longitude: float,
    altitude: float | None = None,
    *,
    path: Path | None = None,
) -> bytes:
    """The bytes of `jpeg` with its GPS position set (module docstring); without
    `altitude`, the picture's altitude tags are removed. The image data is untouched.

    Raises `RdcError` (naming `path`) when `jpeg` is not a JPEG file or its EXIF would pass
    the 64 KiB of a JPEG segment, `ValueError` for a position off the globe."""
    tags = gps_tags(latitude, longitude, altitude)
    segments = _segments(jpeg, path)
    exif = next(
        (
            s
            for s in segments
            if s.marker == _APP1 and jpeg[s.start + 4 : s.end].startswith(b"Exif\0")
        ),
        None,
    )
    if exif is None:
        block = _new_exif_block(tags)
        after_jfif = [s for s in segments[:1] if s.marker == _APP0]
        start = end = after_jfif[0].end if after_jfif else 2
    else:
        tiff = jpeg[exif.start + 4 + len(_EXIF_HEADER) : exif.end]
        block = _EXIF_HEADER + _with_gps(tiff, tags, path)
        start, end = exif.start, exif.end
    if len(block) > _SEGMENT_MAX:
        raise RdcError(
            f"its EXIF block would take {len(block)} bytes, more than a JPEG segment holds "
            f"({_SEGMENT_MAX})",
            path=path,
            fix="strip the picture's other metadata first (e.g. `exiftool -all= FILE`)",
        )
    segment = struct.pack(">BBH", 0xFF, _APP1, len(block) + 2) + block
    return jpeg[:start] + segment + jpeg[end:]


def write_gps(
    path: Path | str,
    latitude: float,
    longitude: float,
    altitude: float | None = None,
    *,
    output: Path | str | None = None,
) -> Path:
    """Write the JPEG `path` with its GPS position set (`set_gps`) to `output`, or in place
    without one; atomically (a temporary sibling renamed), with `path`'s permissions.
    Returns the path written."""
    path = Path(path)
    target = path if output is None else Path(output)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise RdcError(f"cannot read the picture: {error}", path=path) from error
    edited = set_gps(data, latitude, longitude, altitude, path=path)
    with atomic_path(target) as tmp:
        tmp.write_bytes(edited)
        shutil.copymode(path, tmp)
    return target


def read_gps(path: Path | str) -> tuple[float, float, float | None] | None:
    """(latitude, longitude, altitude or None) of a picture's EXIF, None without a GPS
    position; `RdcError` when its GPS is unreadable or it is not a picture."""
    path = Path(path)
    try:
        info = read_exif(path)
    except OSError as error:
        raise RdcError(f"not a picture Pillow can read: {error}", path=path) from error
    if info.has_gps:
        assert info.latitude is not None and info.longitude is not None
        return info.latitude, info.longitude, info.altitude
    if info.problem is not None and "GPS" in info.problem:
        raise RdcError(info.problem, path=path, fix="write the position again (edit_exif.py)")
    return None
