"""The centroid file and the float32 precision it buys.

LAS coordinates are float64 in the system CRS (values up to millions of
metres); the PLY files of the pipeline are float32, which holds such values only
to the metre. Every georeferenced position is therefore stored minus one
centroid (docs/formats.md, "world" frame), written as `<cloud>_centroid.txt`: three
lines, x, y, z, each the shortest decimal that reads back to the same float64.

float32 has a 24-bit significand: a value below 2**15 m = 32 768 m is rounded by
at most 2**-10 m = 0.98 mm. A cloud whose points all lie within 32 km of the
centroid (on each axis) keeps every point within 1 mm; a scene 10 km across
does, whatever its position on Earth. A larger one is refused.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError
from rdc.fsutil import write_text_atomic

logger = logging.getLogger(__name__)

PRECISION_TOLERANCE_M = 1e-3
FLOAT32_SAFE_OFFSET_M = 2.0**15


def centroid_path_for(ply_path: Path | str) -> Path:
    """`Lidar/cloud.ply` -> `Lidar/cloud_centroid.txt`."""
    ply_path = Path(ply_path)
    return ply_path.with_name(f"{ply_path.stem}_centroid.txt")


def write_centroid(path: Path | str, centroid: npt.ArrayLike) -> Path:
    """Write a (3,) float64 centroid (system coordinates, metres) as three lines, atomically."""
    values = np.asarray(centroid, dtype=np.float64).reshape(-1)
    if values.shape != (3,) or not np.isfinite(values).all():
        raise ValueError(f"{values=} but expected 3 finite numbers.")
    write_text_atomic(path, "".join(f"{float(v)!r}\n" for v in values))
    return Path(path)


def read_centroid(path: Path | str) -> np.ndarray:
    """Read a centroid file: three numbers (one a line, or on one line), float64.

    Raises `RdcError` when the file is missing or does not hold 3 finite numbers.
    """
    path = Path(path)
    if not path.is_file():
        raise RdcError(
            "no such centroid file", path=path, fix="give the <cloud>_centroid.txt las2ply wrote"
        )
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except ValueError as error:
        raise RdcError(
            f"not a centroid file: {error}", path=path, fix="it must hold 3 numbers"
        ) from error
    if values.shape != (3,) or not np.isfinite(values).all():
        raise RdcError(
            f"a centroid file holds 3 finite numbers, this one {values.size}",
            path=path,
            fix="it must hold x, y, z, one a line",
        )
    return values


def float32_rounding_bound_m(max_abs_m: float) -> float:
    """The largest float32 rounding error (metres) on a value of magnitude up to `max_abs_m`."""
    return float(np.spacing(np.float32(abs(max_abs_m)))) / 2.0


def check_centred_precision(
    mins: npt.ArrayLike,
    maxs: npt.ArrayLike,
    centroid: npt.ArrayLike,
    path: Path | str,
    tolerance_m: float = PRECISION_TOLERANCE_M,
) -> float:
    """Check that a cloud spanning `mins..maxs`, minus `centroid`, fits float32.

    Returns the guaranteed worst rounding error in metres; raises `RdcError`
    with the reason when it exceeds the tolerance.
    """
    lo = np.asarray(mins, dtype=np.float64) - np.asarray(centroid, dtype=np.float64)
    hi = np.asarray(maxs, dtype=np.float64) - np.asarray(centroid, dtype=np.float64)
    reach = float(np.max(np.abs(np.concatenate([lo, hi]))))
    bound = float32_rounding_bound_m(reach)
    if bound > tolerance_m:
        raise RdcError(
            f"its points reach {reach / 1000:.1f} km from the centroid: stored as float32 they "
            f"would move by up to {bound * 1000:.1f} mm (the limit is {tolerance_m * 1000:g} mm, "
            f"which holds within {FLOAT32_SAFE_OFFSET_M / 1000:.1f} km of the centroid)",
            path=path,
            fix=(
                "crop the cloud to the area the pictures and videos cover (e.g. `pdal translate "
                "--filters.crop.bounds=...`), or, when --centroid_path points far away, give a "
                "centroid inside the scene"
            ),
        )
    logger.debug("%s: reach %.1f m from the centroid, float32 error <= %.3g m", path, reach, bound)
    return bound
