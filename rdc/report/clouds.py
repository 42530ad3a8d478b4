"""Point clouds for the report, read a sample at a time so that memory stays bounded.

PLY files are mapped, not loaded (`plyfile`'s `mmap`): a cloud of any size costs only
the points taken, every k-th one.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, overload

import numpy as np
from numpy.typing import NDArray

from rdc.report.context import ReportContext

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PlyCounts:
    """The element counts a PLY file's header announces."""

    vertices: int
    faces: int


def ply_counts(path: Path) -> PlyCounts:
    """The vertex and face counts of the PLY header of `path` (the data is not read)."""
    counts = {"vertex": 0, "face": 0}
    with open(path, "rb") as file:
        if file.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        for _ in range(1000):
            line = file.readline()
            if not line or line.strip() == b"end_header":
                break
            words = line.split()
            if len(words) == 3 and words[0] == b"element":
                counts[words[1].decode(errors="replace")] = int(words[2])
    return PlyCounts(counts["vertex"], counts["face"])


@overload
def sample_ply(path: Path, max_points: int) -> F64: ...
@overload
def sample_ply(
    path: Path, max_points: int, *, normals: Literal[True]
) -> tuple[F64, F64 | None]: ...
def sample_ply(
    path: Path, max_points: int, *, normals: bool = False
) -> F64 | tuple[F64, F64 | None]:
    """At most `max_points` vertices of the PLY at `path`, every k-th, (N, 3) float64; with
    `normals`, also their `nx`, `ny`, `nz` (None when the file has none)."""
    from plyfile import PlyData

    vertex = PlyData.read(str(path), mmap=True)["vertex"]
    step = max(1, math.ceil(vertex.count / max(max_points, 1)))
    data = vertex.data[::step]
    xyz = np.column_stack([np.asarray(data[axis], dtype=np.float64) for axis in "xyz"])
    if not normals:
        return xyz
    names = set(data.dtype.names or ())
    if not {"nx", "ny", "nz"} <= names:
        return xyz, None
    return xyz, np.column_stack([np.asarray(data[n], dtype=np.float64) for n in ("nx", "ny", "nz")])


def transformed(xyz: F64, matrix: F64) -> F64:
    """`xyz` (N, 3) mapped by the 4 x 4 `matrix`."""
    return xyz @ matrix[:3, :3].T + matrix[:3, 3]


def lidar_points(ctx: ReportContext, max_points: int) -> F64 | None:
    """At most `max_points` of the lidar, in the lidar's frame (the telemetry's: the system
    minus the centroid); None when there is none. Without `lidar.mlp` (the no-lidar
    pipeline), the cloud of `aligned.mlp` moved back by `matrix_thorough.txt`."""
    key = f"lidar:{max_points}"
    if key not in ctx.cache:
        ctx.cache[key] = _lidar_points(ctx, max_points)
    result: F64 | None = ctx.cache[key]
    return result


def _lidar_points(ctx: ReportContext, max_points: int) -> F64 | None:
    from rdc.formats.meshlab import read_project

    workspace = ctx.layout.workspace
    after = np.eye(4)
    if workspace.lidar_mlp.is_file():
        project_path = workspace.lidar_mlp
    elif workspace.aligned_mlp.is_file() and ctx.registration() is not None:
        project_path = workspace.aligned_mlp
        after = ctx.registration()  # type: ignore[assignment]
    else:
        return None
    meshes = [m for m in read_project(project_path).meshes if m.path.is_file()]
    if not meshes:
        return None
    counts = [ply_counts(m.path).vertices for m in meshes]
    total = max(sum(counts), 1)
    parts = []
    for item, count in zip(meshes, counts, strict=True):
        budget = max(1, round(max_points * count / total))
        xyz = sample_ply(item.path, budget)
        parts.append(transformed(xyz, after @ item.project_from_mesh))
    return np.concatenate(parts)
