"""Reading LAS/LAZ and PLY point clouds, writing PLY.

LAS/LAZ is read with laspy (every version 1.0 to 1.4, every point format 0 to
10; LAZ through the lazrs backend). PLY is read and written with plyfile. Every
file this module writes goes through `rdc.fsutil.atomic_path`, so a failure
never leaves a half-written output.

What a bad file gives: an `RdcError` naming the file, what is wrong with it and
what to do (an empty, truncated or corrupt LAS/LAZ, a PLY without x, y, z, a
LAZ file when no LAZ backend is installed).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
from plyfile import PlyData, PlyElement

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.fsutil import atomic_path

logger = logging.getLogger(__name__)

LAS_SUFFIXES = (".las", ".laz")
PLY_SUFFIXES = (".ply",)
CLOUD_SUFFIXES = LAS_SUFFIXES + PLY_SUFFIXES

_CORRUPT_FIX = "the file is empty, truncated or corrupt: export or copy it again"
_LAZ_FIX = "install a LAZ backend: pip install 'laspy[lazrs]'"
# float32 keeps 1 mm (half its spacing) for |value| < 2**15 m.
FLOAT32_HALF_SPACING_TOLERANCE_M = 1e-3


def laz_backends() -> tuple[laspy.LazBackend, ...]:
    """The LAZ decompression backends laspy can use here (empty when none is installed)."""
    return tuple(laspy.LazBackend.detect_available())


@dataclass(frozen=True)
class LasFile:
    """The points of a LAS/LAZ file, kept as the file stores them.

    Positions are the integer records `X`, `Y`, `Z` with the header's `scales` and
    `offsets`: the position in the file's CRS is `X * scale + offset` (float64,
    usually metres). Keeping the integers lets the caller centre the cloud without
    holding a float64 copy of every point, and makes the centroid exact.

    Attributes:
        path: the file read.
        header: laspy's header (version, point format, CRS VLRs, bounds).
        X, Y, Z: (N,) int32 raw coordinates (contiguous).
        scales, offsets: (3,) float64.
        rgb: the uint16 red, green, blue channels when the point format has them.
        intensity: (N,) uint16, or None when the file's intensities are all zero.
    """

    path: Path
    header: laspy.LasHeader
    X: np.ndarray
    Y: np.ndarray
    Z: np.ndarray
    scales: np.ndarray
    offsets: np.ndarray
    rgb: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    intensity: np.ndarray | None

    def __len__(self) -> int:
        return len(self.X)

    @property
    def version(self) -> str:
        """The LAS version as written in the file, e.g. `"1.4"`."""
        return str(self.header.version)

    @property
    def point_format(self) -> int:
        """The LAS point format id (0 to 10)."""
        return int(self.header.point_format.id)

    @property
    def colors(self) -> np.ndarray | None:
        """(N, 3) uint16 colours, or None."""
        if self.rgb is None:
            return None
        return np.column_stack(self.rgb).astype(np.uint16, copy=False)

    def axis(self, i: int, origin: float = 0.0) -> np.ndarray:
        """(N,) float64 coordinate `i` (0 x, 1 y, 2 z) minus `origin`, metres."""
        out = (self.X, self.Y, self.Z)[i].astype(np.float64)
        out *= self.scales[i]
        out += self.offsets[i] - origin
        return out

    def xyz(self, origin: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
        """(N, 3) float64 positions in the file's CRS, minus `origin` when given (metres)."""
        o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
        return np.column_stack([self.axis(i, float(o[i])) for i in range(3)])

    def centroid(self) -> np.ndarray:
        """(3,) float64 mean position in the file's CRS (integer sums, exact until divided)."""
        raws = (self.X, self.Y, self.Z)
        sums = np.array([int(raw.sum(dtype=np.int64)) for raw in raws], dtype=np.float64)
        return sums / len(self) * self.scales + self.offsets

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(mins, maxs), each (3,) float64, of the points themselves (not the header's)."""
        raws = (self.X, self.Y, self.Z)
        lo = np.array([raw.min() for raw in raws], dtype=np.float64)
        hi = np.array([raw.max() for raw in raws], dtype=np.float64)
        a, b = lo * self.scales + self.offsets, hi * self.scales + self.offsets
        # a negative scale swaps them
        return np.minimum(a, b), np.maximum(a, b)

    def to_cloud(self, origin: Sequence[float] | np.ndarray | None = None) -> PointCloud:
        """A float64 `PointCloud` in the file's CRS minus `origin`."""
        return PointCloud(xyz=self.xyz(origin), colors=self.colors, intensity=self.intensity)


def _check_exists(path: Path) -> None:
    if not path.exists():
        raise RdcError("no such file", path=path, fix="check the path")
    if path.is_dir():
        raise RdcError("is a folder, not a point cloud file", path=path)
    if path.stat().st_size == 0:
        raise RdcError("the file is empty (0 bytes)", path=path, fix=_CORRUPT_FIX)


_VLR_HEADER_BYTES = 54
_EVLR_HEADER_BYTES = 60


def _check_las_layout(path: Path) -> None:
    """Check the header's sizes and counts against the file before laspy reads it.

    A corrupt header can announce billions of VLRs or points, which laspy would
    try to allocate; this refuses such a file with a clear message first.
    """
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(375)

    def corrupt(what: str) -> RdcError:
        return RdcError(f"not a valid LAS/LAZ file: {what}", path=path, fix=_CORRUPT_FIX)

    if len(head) < 227:
        raise corrupt(f"{size} bytes, shorter than a LAS header (227)")
    if head[:4] != b"LASF":
        raise corrupt(f"signature {head[:4]!r}, expected b'LASF'")
    major, minor = head[24], head[25]
    if major != 1 or minor > 4:
        raise corrupt(f"version {major}.{minor}, expected 1.0 to 1.4")
    header_size, point_offset, n_vlrs = struct.unpack_from("<HII", head, 94)
    point_format = head[104] & 0x3F  # bits 6 and 7 flag LAZ compression
    (record_length,) = struct.unpack_from("<H", head, 105)
    (legacy_count,) = struct.unpack_from("<I", head, 107)
    if point_format > 10:
        raise corrupt(f"point format {point_format}, expected 0 to 10")
    if not 227 <= header_size <= point_offset <= size:
        raise corrupt(
            f"header size {header_size} and point offset {point_offset} do not fit a "
            f"{size}-byte file"
        )
    if header_size + n_vlrs * _VLR_HEADER_BYTES > point_offset:
        raise corrupt(f"{n_vlrs} VLRs announced, more than the header area holds")
    count = legacy_count
    if minor >= 4 and len(head) >= 255:
        evlr_start, n_evlrs, count64 = struct.unpack_from("<QIQ", head, 235)
        count = count64 or legacy_count
        if n_evlrs and evlr_start + n_evlrs * _EVLR_HEADER_BYTES > size:
            raise corrupt(f"{n_evlrs} extended VLRs announced beyond the file's end")
    compressed = bool(head[104] & 0xC0)
    if not compressed and count * record_length > size - point_offset:
        available = (size - point_offset) // max(record_length, 1)
        raise RdcError(
            f"truncated or corrupt: the header announces {count:,} points, the file holds "
            f"{available:,}",
            path=path,
            fix=_CORRUPT_FIX,
        )


def _laz_problem(path: Path, error: BaseException | None = None) -> RdcError:
    detail = f" ({error})" if error is not None else ""
    return RdcError(
        f"cannot decompress LAZ: no LAZ backend available{detail}", path=path, fix=_LAZ_FIX
    )


def read_las_header(path: Path | str) -> laspy.LasHeader:
    """Only the header and VLRs of a LAS/LAZ file (fast: no point is read)."""
    path = Path(path)
    _check_exists(path)
    _check_las_layout(path)
    try:
        with laspy.open(path, laz_backend=laz_backends() or None) as reader:
            return reader.header
    except Exception as error:
        raise _read_error(path, error) from error


def _read_error(path: Path, error: BaseException) -> RdcError:
    message = str(error)
    if "LazBackend" in message or "laz backend" in message.lower():
        return _laz_problem(path, error)
    return RdcError(
        f"cannot read LAS/LAZ file: {type(error).__name__}: {message}", path=path, fix=_CORRUPT_FIX
    )


def read_las(path: Path | str) -> LasFile:
    """Read every point of a LAS or LAZ file.

    Raises `RdcError` when the file is missing, empty, truncated or corrupt (its
    header announces more points than it holds), holds no point, or is LAZ
    while no LAZ backend is installed.
    """
    path = Path(path)
    _check_exists(path)
    _check_las_layout(path)
    backends = laz_backends()
    if path.suffix.lower() == ".laz" and not backends:
        raise _laz_problem(path)
    try:
        header, records = _read_points(path, backends)
    except Exception as error:
        raise _read_error(path, error) from error
    announced = int(header.point_count)
    held = len(records)
    if held != announced:
        raise RdcError(
            f"truncated or corrupt: the header announces {announced:,} points, "
            f"the file holds {held:,}",
            path=path,
            fix=_CORRUPT_FIX,
        )
    if held == 0:
        raise RdcError("the file holds no point", path=path, fix="give a cloud with points")
    names = set(records.dtype.names or ())
    rgb = None
    if {"red", "green", "blue"} <= names:
        rgb = (records["red"], records["green"], records["blue"])
    intensity: np.ndarray | None = records["intensity"]
    if intensity is not None and not intensity.any():
        intensity = None
    logger.debug(
        "%s: LAS %s, point format %d, %d points", path, header.version, header.point_format.id, held
    )
    return LasFile(
        path=path,
        header=header,
        X=np.ascontiguousarray(records["X"]),
        Y=np.ascontiguousarray(records["Y"]),
        Z=np.ascontiguousarray(records["Z"]),
        scales=np.asarray(header.scales, dtype=np.float64),
        offsets=np.asarray(header.offsets, dtype=np.float64),
        rgb=rgb,
        intensity=intensity,
    )


def _read_points(
    path: Path, backends: tuple[laspy.LazBackend, ...]
) -> tuple[laspy.LasHeader, np.ndarray]:
    """The header and the raw point records (structured array with fields X, Y, Z, ...).

    An uncompressed file is memory-mapped (read-only: the input folder is never
    written), so that only the columns used are ever read; LAZ is decompressed by laspy.
    """
    with laspy.open(path, laz_backend=backends or None) as reader:
        header = reader.header
        compressed = header.are_points_compressed
    dtype = header.point_format.dtype()
    record_length = header.point_format.size
    if not compressed and dtype.itemsize == record_length and header.point_count > 0:
        available = (path.stat().st_size - header.offset_to_point_data) // record_length
        count = min(int(header.point_count), int(available))
        records = np.memmap(
            path, dtype=dtype, mode="r", offset=header.offset_to_point_data, shape=(count,)
        )
        return header, records
    las = laspy.read(path, laz_backend=backends or None)
    return las.header, las.points.array


_COLOR_NAMES = (
    ("red", "green", "blue"),
    ("r", "g", "b"),
    ("diffuse_red", "diffuse_green", "diffuse_blue"),
)
_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_INTENSITY_NAMES = ("intensity", "scalar_intensity")


def _as_colors(channels: list[np.ndarray]) -> np.ndarray:
    stacked = np.column_stack(channels)
    if stacked.dtype in (np.uint8, np.uint16):
        return stacked
    if (
        np.issubdtype(stacked.dtype, np.floating)
        and stacked.size
        and float(np.nanmax(stacked)) <= 1.0
    ):
        stacked = stacked * 255.0
    return np.clip(np.nan_to_num(stacked), 0, 255).round().astype(np.uint8)


def read_ply(path: Path | str) -> PointCloud:
    """Read the `vertex` element of a PLY file (ASCII or binary).

    Positions keep their stored precision (float32 or float64); colours
    (`red`, `green`, `blue`), intensity and normals (`nx`, `ny`, `nz`) are read
    when present. A PLY without `x`, `y`, `z` vertex properties raises `RdcError`.
    """
    path = Path(path)
    _check_exists(path)
    try:
        ply = PlyData.read(str(path))
        elements = {element.name: element for element in ply.elements}
        if "vertex" not in elements:
            raise RdcError(
                f"no 'vertex' element (elements: {sorted(elements)})",
                path=path,
                fix="give a PLY point cloud with x, y, z vertex properties",
            )
        vertex = elements["vertex"]
        data = vertex.data
        names = {name.lower(): name for name in (data.dtype.names or ())}
        missing = [axis for axis in "xyz" if axis not in names]
        if missing:
            raise RdcError(
                f"the vertices have no {', '.join(missing)} property "
                f"(they have: {', '.join(names.values())})",
                path=path,
                fix="give a PLY point cloud with x, y, z vertex properties",
            )
        xyz = np.column_stack([np.asarray(data[names[a]]) for a in "xyz"])
        if not np.issubdtype(xyz.dtype, np.floating):
            xyz = xyz.astype(np.float64)
        colors = None
        for triple in _COLOR_NAMES:
            if all(name in names for name in triple):
                colors = _as_colors([np.asarray(data[names[name]]) for name in triple])
                break
        normals = None
        for triple in _NORMAL_NAMES:
            if all(name in names for name in triple):
                normals = np.column_stack([np.asarray(data[names[n]]) for n in triple]).astype(
                    np.float32
                )
                break
        intensity = None
        for name in _INTENSITY_NAMES:
            if name in names:
                intensity = np.asarray(data[names[name]]).copy()
                break
    except RdcError:
        raise
    except Exception as error:
        raise RdcError(
            f"cannot read PLY file: {type(error).__name__}: {error}", path=path, fix=_CORRUPT_FIX
        ) from error
    if len(xyz) == 0:
        raise RdcError("the file holds no point", path=path, fix="give a cloud with points")
    if not np.isfinite(xyz).all():
        bad = int((~np.isfinite(xyz)).any(axis=1).sum())
        raise RdcError(f"{bad:,} vertices have a non-finite position", path=path, fix=_CORRUPT_FIX)
    return PointCloud(xyz=xyz, colors=colors, intensity=intensity, normals=normals)


def read_cloud(path: Path | str) -> PointCloud:
    """Read a LAS, LAZ or PLY file (chosen by suffix) as a `PointCloud`.

    LAS/LAZ positions are float64 in the file's CRS (not centred); PLY
    positions are as stored.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in LAS_SUFFIXES:
        return read_las(path).to_cloud()
    if suffix in PLY_SUFFIXES:
        return read_ply(path)
    raise RdcError(
        f"unknown point cloud type {path.suffix!r}",
        path=path,
        fix=f"give a file ending in one of {', '.join(CLOUD_SUFFIXES)}",
    )


def ply_dtype(
    *,
    normals: bool = False,
    colors: np.dtype | None = None,
    intensity: np.dtype | None = None,
    extra: dict[str, np.dtype] | None = None,
) -> np.dtype:
    """The PLY vertex record: float32 x, y, z, then normals, colours, intensity, extras."""
    fields: list[tuple[str, str]] = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if colors is not None:
        color_type = "u1" if colors == np.uint8 else "<u2"
        fields += [("red", color_type), ("green", color_type), ("blue", color_type)]
    if intensity is not None:
        kind = np.dtype(intensity)
        fields.append(("intensity", "<f4" if kind.kind == "f" else kind.newbyteorder("<").str))
    taken = {name for name, _ in fields}
    for name, kind in (extra or {}).items():
        kind = np.dtype(kind)
        if kind.kind not in "uif" or name in taken:
            continue
        fields.append((name, "<f4" if kind == np.float64 else kind.newbyteorder("<").str))
    return np.dtype(fields)


def cloud_ply_dtype(cloud: PointCloud) -> np.dtype:
    """`ply_dtype` for what `cloud` holds."""
    return ply_dtype(
        normals=cloud.normals is not None,
        colors=None if cloud.colors is None else cloud.colors.dtype,
        intensity=None if cloud.intensity is None else cloud.intensity.dtype,
        extra={name: v.dtype for name, v in cloud.extra.items() if v.ndim == 1},
    )


_PLY_TYPES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
              "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip
WRITE_ROWS = 1 << 20
"""Rows a PLY is written by at a time: memory for a chunk, not for the whole cloud again."""


def ply_header(dtype: np.dtype, count: int, comments: Sequence[str] = ()) -> bytes:
    """The header plyfile writes for a binary little-endian `vertex` element of `dtype`."""
    lines = ["ply", "format binary_little_endian 1.0", *(f"comment {c}" for c in comments)]
    lines.append(f"element vertex {count}")
    for name in dtype.names or ():
        kind = dtype[name]
        lines.append(f"property {_PLY_TYPES[kind.str.lstrip('<>|=')]} {name}")
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def write_ply_record(path: Path | str, record: np.ndarray, *, comments: Sequence[str] = ()) -> Path:
    """Write a filled vertex record (`ply_dtype`) as binary little-endian PLY, atomically."""
    path = Path(path)
    element = PlyElement.describe(record, "vertex")
    with atomic_path(path) as tmp, tmp.open("wb") as stream:
        PlyData([element], text=False, byte_order="<", comments=list(comments)).write(stream)
    logger.debug("wrote %d points to %s", len(record), path)
    return path


def check_float32_fits(
    xyz: np.ndarray, tolerance_m: float = FLOAT32_HALF_SPACING_TOLERANCE_M
) -> float:
    """The worst float32 rounding error (metres) of positions as large as `xyz`'s.

    Raises `ValueError` when it exceeds `tolerance_m` (the positions should have
    been centred first).
    """
    if len(xyz) == 0:
        return 0.0
    largest = float(np.abs(xyz).max())
    error = float(np.spacing(np.float32(largest))) / 2
    if error > tolerance_m:
        raise ValueError(
            f"positions up to {largest:.1f} m lose up to {error * 1000:.2f} mm in float32; "
            "centre them first"
        )
    return error


def write_ply(path: Path | str, cloud: PointCloud, *, comments: Sequence[str] = ()) -> Path:
    """Write `cloud` as binary little-endian PLY, atomically.

    Vertex properties: float32 `x`, `y`, `z`; float32 `nx`, `ny`, `nz` when the
    cloud has normals; `red`, `green`, `blue` (uchar or ushort as stored) when it
    has colours; `intensity` when it has intensities. float64 positions are cast
    to float32 after checking that no position loses more than 1 mm
    (`check_float32_fits`). The bytes plyfile writes, `WRITE_ROWS` rows at a time.
    """
    if cloud.xyz.dtype != np.float32:
        check_float32_fits(cloud.xyz)
    dtype = cloud_ply_dtype(cloud)
    columns: list[tuple[str, np.ndarray]] = [(a, cloud.xyz[:, i]) for i, a in enumerate("xyz")]
    if cloud.normals is not None:
        columns += [(a, cloud.normals[:, i]) for i, a in enumerate(("nx", "ny", "nz"))]
    if cloud.colors is not None:
        columns += [(c, cloud.colors[:, i]) for i, c in enumerate(("red", "green", "blue"))]
    if cloud.intensity is not None:
        columns.append(("intensity", cloud.intensity))
    columns += [(n, v) for n, v in cloud.extra.items() if n in (dtype.names or ())]
    path = Path(path)
    n = len(cloud)
    record = np.empty(min(n, WRITE_ROWS), dtype=dtype)
    with atomic_path(path) as tmp, tmp.open("wb") as stream:
        stream.write(ply_header(dtype, n, comments))
        for start in range(0, n, WRITE_ROWS):
            part = record[: min(n - start, WRITE_ROWS)]
            for name, values in columns:
                part[name] = values[start : start + len(part)]
            stream.write(part.tobytes())
    logger.debug("wrote %d points to %s", n, path)
    return path
