"""GPS (WGS84 latitude, longitude, altitude) to the `--system` CRS (and back) and to local ENU.

docs/formats.md: the system CRS is projected, metres, x east, y north, z up; the
image GPS altitude is taken as the system's z as it is (no geoid model), so only
the horizontal part of `--system` is used for the conversion.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt
import pyproj

from rdc.formats.crs import (
    crs_label,
    horizontal_crs,
    is_far_outside,
    parse_system,
    projected_bounds,
)

FloatArray = npt.NDArray[np.float64]


@lru_cache(maxsize=8)
def _to_system(system: str) -> pyproj.Transformer:
    crs = parse_system(system)
    assert crs is not None
    return pyproj.Transformer.from_crs("EPSG:4326", horizontal_crs(crs), always_xy=True)


def check_system(system: str) -> None:
    """Raise `RdcError` when `--system` is not a projected CRS in metres."""
    _to_system(system)


def gps_to_system(
    latitude_deg: npt.ArrayLike,
    longitude_deg: npt.ArrayLike,
    altitude_m: npt.ArrayLike,
    system: str,
) -> FloatArray:
    """`(N, 3)` system coordinates (x east, y north, z = altitude), metres, not centred.

    NaN in, NaN out. Raises `RdcError` for a `system` that is not a projected metric CRS.
    """
    lat = np.atleast_1d(np.asarray(latitude_deg, dtype=np.float64))
    lon = np.atleast_1d(np.asarray(longitude_deg, dtype=np.float64))
    alt = np.atleast_1d(np.asarray(altitude_m, dtype=np.float64))
    x, y = _to_system(system).transform(lon, lat)
    out = np.stack([np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), alt], axis=-1)
    out[~np.isfinite(lat) | ~np.isfinite(lon)] = np.nan
    return out


def outside_system(
    latitude_deg: npt.ArrayLike, longitude_deg: npt.ArrayLike, system: str
) -> str | None:
    """What is wrong when GPS positions lie far outside `--system`'s area of use (by the
    rule of the lidar files' CRS check, `rdc.formats.crs.is_far_outside`): the CRS, where
    the positions are, how far the projection's scale is off there, and the UTM zone to
    use instead; None when they lie inside (or nothing is known of the area)."""
    lat = np.atleast_1d(np.asarray(latitude_deg, dtype=np.float64))
    lon = np.atleast_1d(np.asarray(longitude_deg, dtype=np.float64))
    known = np.isfinite(lat) & np.isfinite(lon)
    if not known.any():
        return None
    crs = parse_system(system)
    assert crs is not None
    bounds = projected_bounds(crs)
    if bounds is None:
        return None
    xy = gps_to_system(lat[known], lon[known], np.zeros(int(known.sum())), system)[:, :2]
    if not is_far_outside(xy.min(axis=0), xy.max(axis=0), bounds, geographic=False):
        return None
    mid_lat, mid_lon = float(np.median(lat[known])), float(np.median(lon[known]))
    factors = pyproj.Proj(horizontal_crs(crs)).get_factors(mid_lon, mid_lat)
    scale = float(factors.meridional_scale)
    zone = int((mid_lon + 180.0) // 6.0) % 60 + 1
    utm = f"EPSG:{32600 + zone if mid_lat >= 0 else 32700 + zone}"
    return (
        f"the GPS positions (latitude {mid_lat:.4f}, longitude {mid_lon:.4f}) lie far outside "
        f"the area of use of --system {crs_label(crs)}: distances there are "
        f"{100 * (scale - 1):+.2f} % off (the projection's scale factor {scale:.4f}), and so "
        f"is the georegistration's scale; give --system the site's CRS (its UTM zone: {utm})"
    )


@lru_cache(maxsize=8)
def _from_system(system: str) -> pyproj.Transformer:
    crs = parse_system(system)
    assert crs is not None
    return pyproj.Transformer.from_crs(horizontal_crs(crs), "EPSG:4326", always_xy=True)


def system_to_gps(xyz: npt.ArrayLike, system: str) -> FloatArray:
    """`(N, 3)` latitude, longitude (degrees) and altitude (the system's z) of `(N, 3)`
    system coordinates: the inverse of `gps_to_system`. NaN in, NaN out."""
    points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    lon, lat = _from_system(system).transform(points[:, 0], points[:, 1])
    out = np.column_stack([np.asarray(lat, np.float64), np.asarray(lon, np.float64), points[:, 2]])
    out[~np.isfinite(points[:, :2]).all(axis=1)] = np.nan
    return out


@lru_cache(maxsize=1)
def _to_ecef() -> pyproj.Transformer:
    return pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


def gps_to_enu(
    latitude_deg: npt.ArrayLike,
    longitude_deg: npt.ArrayLike,
    altitude_m: npt.ArrayLike,
    reference_lla: tuple[float, float, float],
) -> FloatArray:
    """`(N, 3)` east, north, up (metres) in the tangent frame at `reference_lla`
    (latitude, longitude in degrees, ellipsoidal altitude in metres), through ECEF."""
    lat = np.atleast_1d(np.asarray(latitude_deg, dtype=np.float64))
    lon = np.atleast_1d(np.asarray(longitude_deg, dtype=np.float64))
    alt = np.atleast_1d(np.asarray(altitude_m, dtype=np.float64))
    ecef = np.stack(_to_ecef().transform(lon, lat, alt), axis=-1)
    ref_lat, ref_lon, ref_alt = reference_lla
    origin = np.array(_to_ecef().transform(ref_lon, ref_lat, ref_alt))
    phi, lam = np.radians(ref_lat), np.radians(ref_lon)
    enu_from_ecef = np.array(
        [
            [-np.sin(lam), np.cos(lam), 0.0],
            [-np.sin(phi) * np.cos(lam), -np.sin(phi) * np.sin(lam), np.cos(phi)],
            [np.cos(phi) * np.cos(lam), np.cos(phi) * np.sin(lam), np.sin(phi)],
        ]
    )
    result: FloatArray = (ecef - origin) @ enu_from_ecef.T
    return result
