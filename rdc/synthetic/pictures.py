"""EXIF of the photogrammetry pictures: camera make, model, focal length, and a noisy GPS fix.

The GPS position is the true camera centre (EPSG:2154) plus Gaussian noise,
converted to WGS84 with pyproj; the altitude is the system z (docs/formats.md: EXIF
altitude is taken as the system's z). The GPS tags are `rdc.media.exif.gps_tags`, the ones
`edit_exif.py` writes.
"""

from __future__ import annotations

import datetime
from fractions import Fraction

import numpy as np
import pyproj
from numpy.typing import NDArray
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

from rdc.media.exif import gps_tags
from rdc.synthetic.cameras import SENSOR_WIDTH_MM, SyntheticCamera

F64 = NDArray[np.float64]

MAKE = "RDC"
MODEL = "Synthetic survey camera"
GPS_IFD = 0x8825
EXIF_IFD = 0x8769
_TAG_MAKE, _TAG_MODEL, _TAG_DATETIME = 0x010F, 0x0110, 0x0132
_TAG_DATETIME_ORIGINAL, _TAG_FOCAL, _TAG_FOCAL35 = 0x9003, 0x920A, 0xA405
_TAG_WIDTH, _TAG_HEIGHT = 0xA002, 0xA003
_GPS_VERSION = 0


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
    gps.update(gps_tags(lat_deg, lon_deg, altitude_m))
    return exif.tobytes()
