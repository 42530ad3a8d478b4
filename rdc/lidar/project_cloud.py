"""One cloud from a MeshLab project, optionally with normals (ETH3D `NormalEstimator`'s role).

`merge_project(mlp, output_ply)` places every mesh of the project with its
`project_from_mesh` matrix, stacks them, optionally computes normals
(`rdc.lidar.normals`) and writes one PLY in the project's frame; the seed uses
it as `NormalEstimator -i lidar.mlp -o lidar_with_normals.ply` (steps 8 and 9).
Normals already in the files are rotated with their points; new ones are
computed on the merged cloud, so that scans overlap in every neighbourhood.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.lidar.cloud import PointCloud
from rdc.lidar.icp import apply_transform
from rdc.lidar.io import read_cloud, write_ply
from rdc.lidar.meshlab import read_project
from rdc.lidar.normals import NormalsMethod, estimate_normals

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class NormalsOptions:
    """How to compute normals (the seed's `--normals_method`, `_radius`, `_neighbours`).

    Attributes:
        method: `radius` (default, as in the seed) or `neighbours`.
        radius_m: neighbourhood radius for `radius`, metres.
        neighbours: neighbourhood size for `neighbours`.
        viewpoints: sensor position(s) in the project frame to orient towards; None: upwards.
    """

    method: NormalsMethod = NormalsMethod.RADIUS
    radius_m: float = 0.2
    neighbours: int = 8
    viewpoints: npt.ArrayLike | None = None


def placed_cloud(path: Path | str, project_from_mesh: np.ndarray) -> PointCloud:
    """The cloud of one mesh file in the project frame (float64; normals rotated)."""
    cloud = read_cloud(path)
    xyz = apply_transform(project_from_mesh, cloud.xyz)
    normals = None
    if cloud.normals is not None:
        rotated = cloud.normals.astype(np.float64) @ project_from_mesh[:3, :3].T
        length = np.linalg.norm(rotated, axis=1, keepdims=True)
        normals = (rotated / np.where(length > 0, length, 1.0)).astype(np.float32)
    return cloud.with_xyz(xyz, normals)


def merge_project(
    mlp_path: Path | str, output_path: Path | str, normals: NormalsOptions | None = None
) -> PointCloud:
    """Write every mesh of `mlp_path`, placed, as one PLY at `output_path`; return the cloud.

    With `normals`, normals are (re)computed on the merged cloud.
    """
    project = read_project(mlp_path)
    if not project.meshes:
        raise ValueError(f"{mlp_path}: the project has no mesh.")
    clouds = [placed_cloud(m.path, m.project_from_mesh) for m in project.meshes]
    merged = PointCloud.concatenate(clouds)
    if normals is not None:
        vectors = estimate_normals(
            merged.xyz,
            method=normals.method,
            k=normals.neighbours,
            radius_m=normals.radius_m,
            viewpoints=normals.viewpoints,
        )
        merged = merged.with_xyz(merged.xyz, vectors)
    write_ply(output_path, merged, comments=[f"rdc merged from {Path(mlp_path).name}"])
    logger.info(
        "%s: %d meshes, %d points -> %s", mlp_path, len(project.meshes), len(merged), output_path
    )
    return merged
