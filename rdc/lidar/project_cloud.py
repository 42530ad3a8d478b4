"""One cloud from a MeshLab project, optionally with normals (ETH3D `NormalEstimator`'s role).

`merge_project(mlp, output_ply)` places every mesh of the project with its
`project_from_mesh` matrix, stacks them, optionally computes normals
(`rdc.lidar.normals`) and writes one PLY in the project's frame; the original uses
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

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_cloud, write_ply
from rdc.lidar.meshlab import read_project
from rdc.lidar.normals import NormalsMethod, estimate_normals

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class NormalsOptions:
    """How to compute normals (the original's `--normals_method`, `_radius`, `_neighbours`).

    Attributes:
        method: `radius` (default, as in the original) or `neighbours`.
        radius_m: neighbourhood radius for `radius`, metres.
        neighbours: neighbourhood size for `neighbours`.
        viewpoints: sensor position(s) in the project frame to orient towards; None: upwards.
    """

    method: NormalsMethod = NormalsMethod.RADIUS
    radius_m: float = 0.2
    neighbours: int = 8
    viewpoints: npt.ArrayLike | None = None


def transform_cloud(cloud: PointCloud, project_from_mesh: np.ndarray) -> PointCloud:
    """`cloud` mapped by a 4 x 4 similarity or affine transform (positions float32).

    Normals are mapped with the inverse transpose and re-normalised, so a
    transform holding a scale (a similarity) keeps them right.
    """
    matrix = np.asarray(project_from_mesh, dtype=np.float64)
    linear, offset = matrix[:3, :3], matrix[:3, 3]
    identity = np.allclose(matrix, np.eye(4))
    xyz = cloud.xyz if identity else cloud.xyz.astype(np.float64) @ linear.T + offset
    normals = cloud.normals
    if normals is not None and not identity:
        mapped = normals.astype(np.float64) @ np.linalg.inv(linear)  # (A^-T n) as rows
        length = np.linalg.norm(mapped, axis=1, keepdims=True)
        normals = (mapped / np.where(length > 0, length, 1.0)).astype(np.float32)
    return PointCloud(
        xyz=np.asarray(xyz, dtype=np.float32),
        colors=cloud.colors,
        intensity=cloud.intensity,
        normals=normals,
    )


def placed_cloud(path: Path | str, project_from_mesh: np.ndarray) -> PointCloud:
    """The cloud of one mesh file in the project frame."""
    return transform_cloud(read_cloud(path), project_from_mesh)


def load_project_cloud(mlp_path: Path | str) -> PointCloud:
    """Every scan of the MeshLab project `mlp_path`, placed in its frame and stacked."""
    project = read_project(mlp_path)
    if not project.meshes:
        raise RdcError("the MeshLab project lists no scan", path=mlp_path)
    clouds = []
    for item in project.meshes:
        cloud = placed_cloud(item.path, item.project_from_mesh)
        logger.info("%s: %d points", item.path.name, len(cloud.xyz))
        clouds.append(cloud)
    return clouds[0] if len(clouds) == 1 else PointCloud.concatenate(clouds)


def merge_project(
    mlp_path: Path | str, output_path: Path | str, normals: NormalsOptions | None = None
) -> PointCloud:
    """Write every mesh of `mlp_path`, placed, as one PLY at `output_path`; return the cloud.

    With `normals`, normals are (re)computed on the merged cloud.
    """
    merged = load_project_cloud(mlp_path)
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
    logger.info("%s: %d points -> %s", mlp_path, len(merged), output_path)
    return merged
