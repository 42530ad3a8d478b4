"""The lidar as the ground-truth steps see it: every scan of a MeshLab project, in its frame.

`aligned.mlp` lists the lidar PLY files with, for each, the 4 x 4
`project_from_mesh` transform that maps it into the reconstruction's (world)
frame (`rdc.lidar.meshlab`). The transform may hold a scale (a similarity),
so normals are mapped with the inverse transpose and re-normalised.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.lidar.cloud import PointCloud
from rdc.lidar.io import read_ply
from rdc.lidar.meshlab import read_project

logger = logging.getLogger(__name__)


def transform_cloud(cloud: PointCloud, project_from_mesh: np.ndarray) -> PointCloud:
    """`cloud` mapped by a 4 x 4 affine transform (positions float32, normals re-normalised)."""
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


def load_project_cloud(mlp_path: Path | str) -> PointCloud:
    """Every scan of the MeshLab project `mlp_path`, transformed into its frame and stacked.

    Positions float32 metres (world frame); normals when every scan has them.
    """
    project = read_project(mlp_path)
    if not project.meshes:
        raise RdcError("the MeshLab project lists no scan", path=mlp_path)
    clouds = []
    for item in project.meshes:
        cloud = transform_cloud(read_ply(item.path), item.project_from_mesh)
        logger.info("%s: %d points", item.path.name, len(cloud))
        clouds.append(cloud)
    return clouds[0] if len(clouds) == 1 else PointCloud.concatenate(clouds)
