"""What a picture's EXIF says: GPS position, focal length, size.

Read with Pillow. Unreadable or inconsistent EXIF never stops the pipeline: the
picture is used without GPS (or focal length) and `ExifInfo.problem` says why,
so that the caller can list such pictures in one warning.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PIL import ExifTags, Image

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
