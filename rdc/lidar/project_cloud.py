"""One cloud from a MeshLab project, optionally with normals (ETH3D `NormalEstimator`'s role).

`merge_project(mlp, output_ply)` places every mesh of the project with its
`project_from_mesh` matrix (`rdc.formats.meshlab.load_project_cloud`), stacks them,
optionally computes normals (`rdc.lidar.normals`) and writes one PLY in the project's
frame; the original uses it as `NormalEstimator -i lidar.mlp -o lidar_with_normals.ply`
(steps 8 and 9). Normals already in the files are rotated with their points; new ones are
computed on the merged cloud, so that scans overlap in every neighbourhood.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy.typing as npt

from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.meshlab import load_project_cloud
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
