"""The coordinate reference system of a lidar file, checked against `--system`.

`parse_system` and `horizontal_crs` are also what GPS positions are converted with
(`rdc.media.gps`).

The pipeline works in one projected CRS in metres (`--system`, e.g.
`epsg:2154`): x east, y north, z up. A lidar file may carry its own CRS (a WKT
or GeoTIFF VLR, read by laspy's `parse_crs`). The rules, in order:

1. The file's CRS does not fit its own coordinates (they lie far outside what
   the CRS can describe, e.g. latitudes beyond 90 degrees, or eastings hundreds
   of kilometres off the CRS's area of use): refused, the CRS cannot be trusted.
2. The file's CRS is geographic (degrees) or geocentric: refused, reproject.
3. The file's CRS is not in metres: refused, reproject.
4. `--system` is given and the file's (horizontal) CRS is a different one:
   refused, naming both.
5. The file has no CRS: accepted with a warning; its coordinates are taken to be
   in `--system`, and are reported (warning) when far outside its area of use.

"Far outside" means more than `max(100 km, a quarter of the area's size)`
beyond the CRS's area of use projected into the CRS, so that points near a
zone's edge are never refused.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import laspy
import numpy as np
import pyproj
from pyproj.exceptions import CRSError

from rdc.errors import RdcError

logger = logging.getLogger(__name__)

FAR_MARGIN_M = 100_000.0
FAR_MARGIN_FRACTION = 0.25
# Longitude may be written -180..180 or 0..360.
GEOGRAPHIC_BOUNDS_DEG = (-180.0, -90.0, 360.0, 90.0)

_REPROJECT_FIX = (
    "reproject the cloud to a projected CRS in metres, e.g. "
    "`pdal translate IN.las OUT.las reprojection --filters.reprojection.out_srs=EPSG:2154`, "
    "then pass that CRS as --system"
)


def crs_label(crs: pyproj.CRS) -> str:
    """`EPSG:2154 (RGF93 / Lambert-93)`, or the CRS's name when it has no EPSG code."""
    code = crs.to_epsg()
    return f"EPSG:{code} ({crs.name})" if code is not None else repr(crs.name)


def horizontal_crs(crs: pyproj.CRS) -> pyproj.CRS:
    """The horizontal part of a compound CRS (e.g. Lambert-93 of `EPSG:2154+5720`), else `crs`."""
    if crs.is_compound and crs.sub_crs_list:
        return crs.sub_crs_list[0]
    return crs


def same_horizontal_crs(a: pyproj.CRS, b: pyproj.CRS) -> bool:
    """Whether two CRSs describe the same horizontal coordinates (axis order aside)."""
    ha, hb = horizontal_crs(a), horizontal_crs(b)
    code_a, code_b = ha.to_epsg(), hb.to_epsg()
    if code_a is not None and code_b is not None:
        return code_a == code_b
    return bool(ha.equals(hb, ignore_axis_order=True))


def parse_system(system: str | pyproj.CRS | None) -> pyproj.CRS | None:
    """`--system` as a pyproj CRS; it must be a projected CRS in metres.

    Raises `RdcError` for an unknown, geographic or non-metric CRS.
    """
    if system is None:
        return None
    if isinstance(system, pyproj.CRS):
        crs = system
    else:
        try:
            crs = pyproj.CRS.from_user_input(system)
        except CRSError as error:
            raise RdcError(
                f"--system {system!r} is not a CRS pyproj knows: {error}",
                fix="give an EPSG code such as epsg:2154",
            ) from error
    horizontal = horizontal_crs(crs)
    if not horizontal.is_projected:
        raise RdcError(
            f"--system {crs_label(crs)} is not a projected CRS: "
            "the pipeline needs metres east, north, up",
            fix="give a projected CRS such as epsg:2154 (France) or the UTM zone of the scene",
        )
    unit = _linear_unit(horizontal)
    if unit is not None:
        raise RdcError(
            f"--system {crs_label(crs)} is in {unit}, not metres", fix="give a CRS in metres"
        )
    return crs


def _linear_unit(crs: pyproj.CRS) -> str | None:
    """None when every axis of `crs` is in metres, else the offending unit's name."""
    for axis in crs.axis_info:
        if abs(axis.unit_conversion_factor - 1.0) > 1e-12:
            return str(axis.unit_name)
    return None


def read_file_crs(header: laspy.LasHeader, path: Path | str) -> pyproj.CRS | None:
    """The CRS stored in a LAS header's VLRs (WKT or GeoTIFF keys), None when there is none.

    Raises `RdcError` when a CRS record is present but cannot be understood.
    """
    try:
        crs = header.parse_crs()
    except Exception as error:
        raise RdcError(
            f"its CRS record cannot be read: {type(error).__name__}: {error}",
            path=path,
            fix="assign a valid CRS to the file, or pass --ignore_file_crs to use --system",
        ) from error
    return crs


def projected_bounds(crs: pyproj.CRS) -> tuple[float, float, float, float] | None:
    """(xmin, ymin, xmax, ymax) the CRS covers, in its own units; None when unknown.

    A geographic CRS covers the whole globe in degrees; a projected CRS, its area
    of use projected into it.
    """
    horizontal = horizontal_crs(crs)
    if horizontal.is_geographic:
        return GEOGRAPHIC_BOUNDS_DEG
    area = horizontal.area_of_use
    if area is None:
        return None
    try:
        transformer = pyproj.Transformer.from_crs(
            horizontal.geodetic_crs, horizontal, always_xy=True
        )
        bounds = transformer.transform_bounds(*area.bounds, densify_pts=21)
    except Exception as error:  # an unusual projection: the check is skipped
        logger.debug("no projected bounds for %s: %s", crs_label(crs), error)
        return None
    if not np.all(np.isfinite(bounds)):
        return None
    return (float(bounds[0]), float(bounds[1]), float(bounds[2]), float(bounds[3]))


def distance_outside(
    mins: np.ndarray, maxs: np.ndarray, bounds: tuple[float, float, float, float]
) -> float:
    """How far (CRS units) the x, y box `mins..maxs` reaches beyond `bounds`; 0 when inside."""
    xmin, ymin, xmax, ymax = bounds
    beyond = [xmin - mins[0], mins[0] - xmax, xmin - maxs[0], maxs[0] - xmax]
    beyond += [ymin - mins[1], mins[1] - ymax, ymin - maxs[1], maxs[1] - ymax]
    return max(0.0, *[float(b) for b in beyond])


def is_far_outside(
    mins: np.ndarray, maxs: np.ndarray, bounds: tuple[float, float, float, float], geographic: bool
) -> bool:
    """Whether the coordinates lie too far beyond `bounds` to belong to that CRS."""
    outside = distance_outside(mins, maxs, bounds)
    if geographic:
        return outside > 1e-6
    size = max(bounds[2] - bounds[0], bounds[3] - bounds[1])
    return outside > max(FAR_MARGIN_M, FAR_MARGIN_FRACTION * size)


def _describe_box(mins: np.ndarray, maxs: np.ndarray) -> str:
    return f"x {mins[0]:.6g}..{maxs[0]:.6g}, y {mins[1]:.6g}..{maxs[1]:.6g}"


def _describe_bounds(bounds: tuple[float, float, float, float]) -> str:
    return f"x {bounds[0]:.6g}..{bounds[2]:.6g}, y {bounds[1]:.6g}..{bounds[3]:.6g}"


@dataclass(frozen=True)
class CrsReport:
    """What the CRS checks found for one file.

    Attributes:
        path: the file.
        file_crs: the CRS stored in the file (None when it has none or it was ignored).
        crs: the CRS its coordinates are taken to be in: the file's, else `--system`,
            else None (unknown).
        warnings: what the user should know (no CRS, coordinates far from `--system`).
    """

    path: Path
    file_crs: pyproj.CRS | None
    crs: pyproj.CRS | None
    warnings: tuple[str, ...] = field(default=())


def check_cloud_crs(
    path: Path | str,
    file_crs: pyproj.CRS | None,
    mins: np.ndarray,
    maxs: np.ndarray,
    system: pyproj.CRS | None = None,
    *,
    ignore_file_crs: bool = False,
    log: bool = True,
) -> CrsReport:
    """Apply the module's rules to one file with coordinates spanning `mins..maxs`.

    Args:
        path: the file, for the messages.
        file_crs: its CRS (`read_file_crs`), or None.
        mins, maxs: (3,) bounds of its coordinates, file units.
        system: the parsed `--system` (`parse_system`), or None.
        ignore_file_crs: treat the file as having no CRS (a CRS known to be wrong).
        log: log the report's warnings.

    Raises `RdcError` as the module docstring says; returns the report otherwise.
    """
    path = Path(path)
    mins = np.asarray(mins, dtype=np.float64)
    maxs = np.asarray(maxs, dtype=np.float64)
    warnings: list[str] = []
    if file_crs is not None and ignore_file_crs:
        warnings.append(f"{path}: ignoring its CRS {crs_label(file_crs)} as asked")
        file_crs = None
    if file_crs is not None:
        horizontal = horizontal_crs(file_crs)
        label = crs_label(file_crs)
        if horizontal.is_geocentric:
            raise RdcError(
                f"its CRS {label} is geocentric (earth-centred x, y, z): z is not the altitude",
                path=path,
                fix=_REPROJECT_FIX,
            )
        if horizontal.is_geographic or horizontal.is_projected:
            bounds = projected_bounds(file_crs)
            if bounds is not None and is_far_outside(mins, maxs, bounds, horizontal.is_geographic):
                raise RdcError(
                    f"its CRS {label} does not fit its coordinates: "
                    f"{_describe_box(mins, maxs)} lie "
                    f"outside what that CRS covers ({_describe_bounds(bounds)})",
                    path=path,
                    fix=(
                        "assign the right CRS to the file (e.g. `pdal translate IN.las OUT.las "
                        "--writers.las.a_srs=EPSG:XXXX`), or pass --ignore_file_crs to take its "
                        "coordinates as --system"
                    ),
                )
            if horizontal.is_geographic:
                raise RdcError(
                    f"its CRS {label} is geographic (degrees): "
                    "the pipeline needs a projected CRS in metres",
                    path=path,
                    fix=_REPROJECT_FIX,
                )
            unit = _linear_unit(horizontal) or (
                _linear_unit(file_crs.sub_crs_list[1])
                if file_crs.is_compound and len(file_crs.sub_crs_list) > 1
                else None
            )
            if unit is not None:
                raise RdcError(
                    f"its CRS {label} is in {unit}: the pipeline works in metres",
                    path=path,
                    fix=_REPROJECT_FIX,
                )
            if system is not None and not same_horizontal_crs(file_crs, system):
                code = horizontal.to_epsg()
                use_instead = (
                    f"--system epsg:{code}" if code is not None else "--system with the file's CRS"
                )
                raise RdcError(
                    f"its CRS {label} differs from --system {crs_label(system)}",
                    path=path,
                    fix=(
                        f"reproject the cloud to {crs_label(system)}, or pass {use_instead} if the "
                        "pictures' and videos' GPS should be converted to the cloud's CRS"
                    ),
                )
            report = CrsReport(path=path, file_crs=file_crs, crs=file_crs, warnings=tuple(warnings))
            if log:
                _log(report)
            return report
        warnings.append(
            f"{path}: its CRS {label} is a local one and cannot be checked; treated as none"
        )
        file_crs = None
    if system is None:
        warnings.append(
            f"{path}: the file has no CRS and no --system was given: "
            "its coordinates are used as they are"
        )
    else:
        warnings.append(
            f"{path}: the file has no CRS: its coordinates are taken to be in {crs_label(system)}"
        )
        bounds = projected_bounds(system)
        if bounds is not None and is_far_outside(mins, maxs, bounds, geographic=False):
            warnings.append(
                f"{path}: its coordinates ({_describe_box(mins, maxs)}) lie far outside the area "
                f"{crs_label(system)} covers ({_describe_bounds(bounds)}): check --system"
            )
    report = CrsReport(path=path, file_crs=None, crs=system, warnings=tuple(warnings))
    if log:
        _log(report)
    return report


def _log(report: CrsReport) -> None:
    for message in report.warnings:
        logger.warning(message)
    if report.crs is not None:
        logger.info("%s: coordinates in %s", report.path, crs_label(report.crs))
