"""LAS/LAZ (or PLY) lidar clouds -> centred float32 PLY files and their centroid.

The first step of the pipeline (the original's step 1, `las2ply.py`). Each input cloud
becomes `<output_folder>/<stem>.ply` in the world frame (system coordinates
minus the centroid, float32, metres) and `<stem>_centroid.txt` (the centroid,
system coordinates, float64). All the clouds of one call share one centroid, so
they share one frame:

- the centroid given (`centroid=`, the CLI's `--centroid_path`), else
- the float64 mean of the first LAS/LAZ cloud's points, else
- zero (only PLY inputs).

PLY inputs are taken to be in the world frame already (docs/formats.md: the input
PLY files are already centred): their points pass through unchanged, only
rewritten in the pipeline's PLY layout; their centroid file holds the shared
centroid (zero when only PLY files are given and no centroid).

Nothing is written before every input's CRS has been checked (`rdc.formats.crs`)
against its header's bounds; each output is written atomically.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyproj

from rdc.errors import RdcError
from rdc.formats.centroid import (
    PRECISION_TOLERANCE_M,
    centroid_path_for,
    check_centred_precision,
    write_centroid,
)
from rdc.formats.cloud_io import (
    CLOUD_SUFFIXES,
    LAS_SUFFIXES,
    LasFile,
    ply_dtype,
    read_las,
    read_las_header,
    read_ply,
    write_ply,
    write_ply_record,
)
from rdc.formats.crs import CrsReport, check_cloud_crs, crs_label, parse_system, read_file_crs

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class ConvertedCloud:
    """One converted cloud.

    Attributes:
        source: the input file.
        ply_path: the PLY written (world frame, float32 metres).
        centroid_path: its centroid file.
        point_count: points written.
        crs: the CRS of the source's coordinates (None when unknown).
        mins, maxs: (3,) float64 bounds of the source's points, system coordinates.
        max_error_m: the largest |float32 - float64| difference measured over every
            coordinate written (metres).
    """

    source: Path
    ply_path: Path
    centroid_path: Path
    point_count: int
    crs: pyproj.CRS | None
    mins: np.ndarray
    maxs: np.ndarray
    max_error_m: float


@dataclass(frozen=True, kw_only=True)
class Las2PlyResult:
    """What `las_to_ply` wrote.

    Attributes:
        clouds: one entry per input, in input order.
        centroid: (3,) float64 shared centroid, system coordinates (metres).
        crs: the CRS the clouds are in (None when no file and no `system` said).
        warnings: the warnings raised on the way (also logged).
    """

    clouds: tuple[ConvertedCloud, ...]
    centroid: np.ndarray
    crs: pyproj.CRS | None
    warnings: tuple[str, ...]

    @property
    def ply_paths(self) -> list[Path]:
        """The PLY files written, in input order."""
        return [cloud.ply_path for cloud in self.clouds]

    @property
    def centroid_path(self) -> Path:
        """The first cloud's centroid file (they all hold the same centroid)."""
        return self.clouds[0].centroid_path


def _validate_inputs(inputs: Sequence[Path | str], output_folder: Path) -> list[Path]:
    paths = [Path(p) for p in inputs]
    if not paths:
        raise RdcError("no input cloud given", fix="give at least one .las, .laz or .ply file")
    stems: dict[str, Path] = {}
    for path in paths:
        if path.suffix.lower() not in CLOUD_SUFFIXES:
            raise RdcError(
                f"unknown point cloud type {path.suffix!r}",
                path=path,
                fix=f"give files ending in one of {', '.join(CLOUD_SUFFIXES)}",
            )
        if not path.is_file():
            raise RdcError("no such file", path=path, fix="check the path")
        if path.stem in stems:
            raise RdcError(
                f"two inputs would both be written as {path.stem}.ply "
                f"({stems[path.stem]} and {path})",
                fix="rename one of them",
            )
        stems[path.stem] = path
        target = output_folder / f"{path.stem}.ply"
        if target.exists() and target.resolve() == path.resolve():
            raise RdcError(
                "the output would overwrite the input itself",
                path=path,
                fix="give an --output_folder other than the input's folder",
            )
    return paths


def _precheck_crs(
    paths: list[Path], system: pyproj.CRS | None, ignore_file_crs: bool, warnings: list[str]
) -> pyproj.CRS | None:
    """Check every LAS header's CRS before anything is written; return the shared CRS."""
    reference = system
    for path in paths:
        if path.suffix.lower() not in LAS_SUFFIXES:
            continue
        header = read_las_header(path)
        file_crs = read_file_crs(header, path)
        report = check_cloud_crs(
            path,
            file_crs,
            np.asarray(header.mins),
            np.asarray(header.maxs),
            reference,
            ignore_file_crs=ignore_file_crs,
        )
        warnings.extend(report.warnings)
        if reference is None and report.crs is not None:
            reference = report.crs
    return reference


def _las_channel_8bit(channel: np.ndarray, wide: bool) -> np.ndarray:
    """LAS colours are 16-bit; many files store 8-bit values in them. Both become uint8."""
    return (channel >> 8).astype(np.uint8) if wide else channel.astype(np.uint8)


def _convert_las(
    las: LasFile,
    output_folder: Path,
    centroid: np.ndarray,
    reference: pyproj.CRS | None,
    ignore_file_crs: bool,
    tolerance_m: float,
    warnings: list[str],
) -> ConvertedCloud:
    path = las.path
    mins, maxs = las.bounds()
    # Checked again on the points' own bounds (a header's bounds can be wrong); only
    # the warnings the header check did not already give are logged.
    report: CrsReport = check_cloud_crs(
        path,
        read_file_crs(las.header, path),
        mins,
        maxs,
        reference,
        ignore_file_crs=ignore_file_crs,
        log=False,
    )
    for message in report.warnings:
        if message not in warnings:
            logger.warning(message)
            warnings.append(message)
    check_centred_precision(mins, maxs, centroid, path, tolerance_m)
    # the PLY record is filled straight from the LAS records, one column at a time
    record = np.empty(
        len(las),
        dtype=ply_dtype(
            colors=None if las.rgb is None else np.dtype(np.uint8),
            intensity=None if las.intensity is None else np.dtype(np.uint16),
        ),
    )
    max_error = 0.0
    for i, axis in enumerate("xyz"):
        exact = las.axis(i, float(centroid[i]))
        single = exact.astype(np.float32)
        record[axis] = single
        exact -= single
        max_error = max(max_error, float(np.abs(exact).max()))
        del exact, single
    if las.rgb is not None:
        wide = max(int(channel.max()) for channel in las.rgb) > 255
        for name, channel in zip(("red", "green", "blue"), las.rgb, strict=True):
            record[name] = _las_channel_8bit(channel, wide)
    if las.intensity is not None:
        record["intensity"] = las.intensity
    ply_path = output_folder / f"{path.stem}.ply"
    crs_text = crs_label(report.crs) if report.crs is not None else "unknown"
    comments = [
        f"rdc las2ply from {path.name}",
        "frame world = system - centroid, metres",
        "centroid " + " ".join(repr(float(v)) for v in centroid),
        f"crs {crs_text}",
    ]
    write_ply_record(ply_path, record, comments=comments)
    centroid_file = write_centroid(centroid_path_for(ply_path), centroid)
    logger.info(
        "%s -> %s: %d points, centred on %s, float32 error <= %.2g m",
        path,
        ply_path,
        len(record),
        np.array2string(centroid, precision=3),
        max_error,
    )
    return ConvertedCloud(
        source=path,
        ply_path=ply_path,
        centroid_path=centroid_file,
        point_count=len(record),
        crs=report.crs,
        mins=mins,
        maxs=maxs,
        max_error_m=max_error,
    )


def _convert_ply(
    path: Path, output_folder: Path, centroid: np.ndarray, tolerance_m: float
) -> ConvertedCloud:
    cloud = read_ply(path)
    mins = cloud.xyz.min(axis=0).astype(np.float64)
    maxs = cloud.xyz.max(axis=0).astype(np.float64)
    check_centred_precision(mins, maxs, np.zeros(3), path, tolerance_m)
    max_error = 0.0
    if cloud.xyz.dtype != np.float32:
        exact = cloud.xyz
        cloud = cloud.with_xyz(exact.astype(np.float32))
        max_error = float(np.max(np.abs(cloud.xyz - exact)))
    ply_path = output_folder / f"{path.stem}.ply"
    comments = [f"rdc las2ply from {path.name}", "frame world (input PLY taken as already centred)"]
    write_ply(ply_path, cloud, comments=comments)
    centroid_file = write_centroid(centroid_path_for(ply_path), centroid)
    logger.info("%s -> %s: %d points passed through (world frame)", path, ply_path, len(cloud))
    return ConvertedCloud(
        source=path,
        ply_path=ply_path,
        centroid_path=centroid_file,
        point_count=len(cloud),
        crs=None,
        mins=mins + centroid,
        maxs=maxs + centroid,
        max_error_m=max_error,
    )


def las_to_ply(
    inputs: Sequence[Path | str],
    output_folder: Path | str,
    *,
    system: str | pyproj.CRS | None = None,
    centroid: npt.ArrayLike | None = None,
    ignore_file_crs: bool = False,
    tolerance_m: float = PRECISION_TOLERANCE_M,
) -> Las2PlyResult:
    """Convert lidar clouds to centred float32 PLY files sharing one centroid.

    Args:
        inputs: `.las`, `.laz` or `.ply` files.
        output_folder: where `<stem>.ply` and `<stem>_centroid.txt` are written
            (created if needed).
        system: the pipeline's CRS (`--system`, e.g. `"epsg:2154"`); see
            `rdc.formats.crs` for how the files' own CRSs are checked against it.
        centroid: (3,) system coordinates to centre on; default: the first
            LAS/LAZ cloud's float64 mean (zero if there is none).
        ignore_file_crs: take the files' coordinates as `system` whatever CRS
            they claim (for a file whose CRS is known to be wrong).
        tolerance_m: the largest float32 rounding error accepted (1 mm).

    Raises `RdcError` for a bad file, a CRS that is refused, or a scene too large
    for float32 around the centroid.
    """
    output_folder = Path(output_folder)
    paths = _validate_inputs(inputs, output_folder)
    system_crs = parse_system(system)
    warnings: list[str] = []
    reference = _precheck_crs(paths, system_crs, ignore_file_crs, warnings)

    las_indices = [i for i, p in enumerate(paths) if p.suffix.lower() in LAS_SUFFIXES]
    first_las: LasFile | None = None
    if centroid is not None:
        shared = np.asarray(centroid, dtype=np.float64).reshape(-1)
        if shared.shape != (3,) or not np.isfinite(shared).all():
            raise RdcError(
                f"a centroid is 3 finite numbers, got {shared}", fix="check --centroid_path"
            )
    elif las_indices:
        first_las = read_las(paths[las_indices[0]])
        shared = first_las.centroid()
        logger.info("centroid from %s: %s", first_las.path, np.array2string(shared, precision=3))
    else:
        shared = np.zeros(3)

    output_folder.mkdir(parents=True, exist_ok=True)
    converted: list[ConvertedCloud] = []
    for i, path in enumerate(paths):
        if i in las_indices:
            las = first_las if first_las is not None and i == las_indices[0] else read_las(path)
            converted.append(
                _convert_las(
                    las, output_folder, shared, reference, ignore_file_crs, tolerance_m, warnings
                )
            )
            if las is first_las:
                first_las = None
            del las
        else:
            converted.append(_convert_ply(path, output_folder, shared, tolerance_m))
    return Las2PlyResult(
        clouds=tuple(converted), centroid=shared, crs=reference, warnings=tuple(warnings)
    )
