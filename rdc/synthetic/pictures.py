"""EXIF of the photogrammetry pictures: camera make, model, focal length, and a noisy GPS fix.

The GPS position is the true camera centre (EPSG:2154) plus Gaussian noise,
converted to WGS84 with pyproj; the altitude is the system z (docs/formats.md: EXIF
altitude is taken as the system's z).
"""

from __future__ import annotations

import datetime
from fractions import Fraction

import numpy as np
import pyproj
from numpy.typing import NDArray
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

from rdc.synthetic.cameras import SENSOR_WIDTH_MM, SyntheticCamera

F64 = NDArray[np.float64]

MAKE = "RDC"
MODEL = "Synthetic survey camera"
GPS_IFD = 0x8825
EXIF_IFD = 0x8769
_TAG_MAKE, _TAG_MODEL, _TAG_DATETIME = 0x010F, 0x0110, 0x0132
_TAG_DATETIME_ORIGINAL, _TAG_FOCAL, _TAG_FOCAL35 = 0x9003, 0x920A, 0xA405
_TAG_WIDTH, _TAG_HEIGHT = 0xA002, 0xA003
_GPS_VERSION, _GPS_LAT_REF, _GPS_LAT, _GPS_LON_REF, _GPS_LON = 0, 1, 2, 3, 4
_GPS_ALT_REF, _GPS_ALT = 5, 6


def system_to_wgs84(xyz_system: F64, epsg: int = 2154) -> F64:
    """(N, 3) longitude, latitude (degrees) and z (unchanged) from system coordinates."""
    transformer = pyproj.Transformer.from_crs(epsg, 4326, always_xy=True)
    lon, lat = transformer.transform(xyz_system[:, 0], xyz_system[:, 1])
    return np.column_stack([lon, lat, xyz_system[:, 2]])


def wgs84_to_system(lon_lat_alt: F64, epsg: int = 2154) -> F64:
    """Inverse of `system_to_wgs84`."""
    transformer = pyproj.Transformer.from_crs(4326, epsg, always_xy=True)
    x, y = transformer.transform(lon_lat_alt[:, 0], lon_lat_alt[:, 1])
    return np.column_stack([x, y, lon_lat_alt[:, 2]])


def _dms(degrees: float) -> tuple[IFDRational, IFDRational, IFDRational]:
    value = abs(degrees)
    d = int(value)
    m = int((value - d) * 60)
    s = (value - d - m / 60) * 3600
    return IFDRational(d, 1), IFDRational(m, 1), IFDRational(Fraction(round(s * 1e6), 10**6))


def exif_bytes(
    camera: SyntheticCamera,
    lon_deg: float,
    lat_deg: float,
    altitude_m: float,
    taken: datetime.datetime,
) -> bytes:
    """The EXIF block of one picture."""
    exif = Image.Exif()
    stamp = taken.strftime("%Y:%m:%d %H:%M:%S")
    exif[_TAG_MAKE] = MAKE
    exif[_TAG_MODEL] = MODEL
    exif[_TAG_DATETIME] = stamp
    sub = exif.get_ifd(EXIF_IFD)
    focal_mm = camera.params[0] * SENSOR_WIDTH_MM / camera.width
    sub[_TAG_DATETIME_ORIGINAL] = stamp
    sub[_TAG_FOCAL] = IFDRational(Fraction(round(focal_mm * 1000), 1000))
    sub[_TAG_FOCAL35] = round(camera.params[0] * 36.0 / camera.width)
    sub[_TAG_WIDTH] = camera.width
    sub[_TAG_HEIGHT] = camera.height
    gps = exif.get_ifd(GPS_IFD)
    gps[_GPS_VERSION] = b"\x02\x03\x00\x00"
    gps[_GPS_LAT_REF] = "N" if lat_deg >= 0 else "S"
    gps[_GPS_LAT] = _dms(lat_deg)
    gps[_GPS_LON_REF] = "E" if lon_deg >= 0 else "W"
    gps[_GPS_LON] = _dms(lon_deg)
    gps[_GPS_ALT_REF] = 0 if altitude_m >= 0 else 1
    gps[_GPS_ALT] = IFDRational(Fraction(round(abs(altitude_m) * 1000), 1000))
    return exif.tobytes()


def read_gps(path: str) -> tuple[float, float, float] | None:
    """(longitude, latitude, altitude) in degrees and metres from a JPEG's EXIF, or None."""
    with Image.open(path) as image:
        gps = image.getexif().get_ifd(GPS_IFD)
    if _GPS_LAT not in gps or _GPS_LON not in gps:
        return None

    def degrees(dms: tuple[float, float, float], ref: str, negative: str) -> float:
        value = float(dms[0]) + float(dms[1]) / 60 + float(dms[2]) / 3600
        return -value if ref == negative else value

    lat = degrees(gps[_GPS_LAT], gps.get(_GPS_LAT_REF, "N"), "S")
    lon = degrees(gps[_GPS_LON], gps.get(_GPS_LON_REF, "E"), "W")
    alt = float(gps.get(_GPS_ALT, 0.0))
    ref = gps.get(_GPS_ALT_REF, 0)
    if ref in (1, b"\x01"):
        alt = -alt
    return lon, lat, alt
