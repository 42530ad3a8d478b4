"""Step 1 of the pipeline, lidar preparation, as one library call.

`prepare_lidar(inputs, lidar_folder, mlp_path)` does what the original's step 1
(and its guide's manual steps 1 to 3) does:

1. `las_to_ply`: every cloud -> `<lidar_folder>/<stem>.ply` + `<stem>_centroid.txt`,
   sharing the first LAS cloud's centroid;
2. statistical outlier removal -> `<stem>_filtered.ply`, then, when a
   resolution is given, voxel subsampling -> `<stem>_subsampled.ply`;
3. a MeshLab project of the cleaned clouds at `mlp_path` (identity matrices),
   and, with several clouds, their ICP alignment (`align_scans`), the first
   cloud staying fixed.

Each file is written atomically; the step runner decides about resuming.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rdc.errors import RdcError
from rdc.formats.centroid import write_centroid
from rdc.formats.cloud_io import CLOUD_SUFFIXES, LAS_SUFFIXES, read_ply, write_ply
from rdc.formats.meshlab import create_project
from rdc.lidar.align_scans import ScanAlignment, align_scans
from rdc.lidar.filtering import SorResult, remove_statistical_outliers, voxel_subsample
from rdc.lidar.las2ply import Las2PlyResult, las_to_ply
from rdc.lidar.pcl_util import cloud_sor, point_cloud_subsampler

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreparedLidar:
    """What `prepare_lidar` wrote.

    Attributes:
        converted: the `las_to_ply` result (PLY files, shared centroid).
        cleaned: the clouds the project holds (filtered and/or subsampled), in input order.
        mlp_path: the MeshLab project.
        alignments: per cloud, when there were several; else None.
    """

    converted: Las2PlyResult
    cleaned: tuple[Path, ...]
    mlp_path: Path
    alignments: list[ScanAlignment] | None


def find_lidar_inputs(folder: Path | str) -> list[Path]:
    """The clouds of an `Input/Lidar` folder: LAS/LAZ first, then PLY, each sorted by name.

    The first LAS/LAZ file therefore gives the centroid, as in the original.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RdcError("no lidar folder", path=folder, fix="put the lidar scans in Input/Lidar")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in CLOUD_SUFFIXES]
    files.sort(key=lambda p: (p.suffix.lower() not in LAS_SUFFIXES, p.name))
    if not files:
        raise RdcError(
            f"no point cloud ({', '.join(CLOUD_SUFFIXES)}) found",
            path=folder,
            fix="put the lidar scans there",
        )
    return files


def clean_cloud(
    input_ply: Path | str,
    output_ply: Path | str,
    *,
    sor: tuple[int, float] | None,
    resolution_m: float | None = None,
) -> tuple[Path, SorResult | None]:
    """SOR (`sor`: `(k, std_ratio)`, None: none) and/or voxel subsampling of one PLY file (the
    original's `CloudSOR`), atomically."""
    cloud = read_ply(input_ply)
    result = None
    if sor is not None:
        cloud, result = remove_statistical_outliers(cloud, int(sor[0]), float(sor[1]))
    if resolution_m is not None:
        cloud = voxel_subsample(cloud, resolution_m)
    write_ply(output_ply, cloud, comments=[f"rdc cleaned from {Path(input_ply).name}"])
    return Path(output_ply), result


def prepare_lidar(
    inputs: Sequence[Path | str],
    lidar_folder: Path | str,
    mlp_path: Path | str,
    *,
    system: str | None,
    sor: tuple[int, float] | None,
    pointcloud_resolution: float | None,
    pcl_util: Path | None,
    ignore_file_crs: bool = False,
    centroid_path: Path | str | None = None,
) -> PreparedLidar:
    """Convert, clean and gather the lidar clouds (see the module docstring).

    Args:
        system: the pipeline's CRS (`--system`, e.g. `"epsg:2154"`); None: the first file's.
        sor: `(k, std_ratio)` of statistical outlier removal (`--SOR`); None skips it.
        pointcloud_resolution: voxel side of the subsampling, metres
            (`--pointcloud_resolution`); None skips it.
        pcl_util: pcl_util's build folder (`--pcl_util`): its `CloudSOR` removes the
            outliers and its `PointCloudSubsampler` subsamples (`rdc.lidar.pcl_util`);
            None: rdc's own SOR and subsampling.
        ignore_file_crs: take the files' coordinates as `system` whatever CRS they claim.
        centroid_path: when given, also receives the shared centroid (e.g. the
            workspace's `centroid.txt`).
    """
    lidar_folder = Path(lidar_folder)
    mlp_path = Path(mlp_path)
    converted = las_to_ply(inputs, lidar_folder, system=system, ignore_file_crs=ignore_file_crs)
    if centroid_path is not None:
        write_centroid(centroid_path, converted.centroid)
    cleaned: list[Path] = []
    for ply in converted.ply_paths:
        current = ply
        if sor is not None and pcl_util is not None:  # pcl_util's CloudSOR
            k, std = sor
            current = cloud_sor(pcl_util, ply, ply.with_name(f"{ply.stem}_filtered.ply"), k, std)
        elif sor is not None:
            current, _ = clean_cloud(ply, ply.with_name(f"{ply.stem}_filtered.ply"), sor=sor)
        subsampled = ply.with_name(f"{ply.stem}_subsampled.ply")
        if pointcloud_resolution is not None and pcl_util is not None:  # PointCloudSubsampler
            current = point_cloud_subsampler(pcl_util, current, subsampled, pointcloud_resolution)
        elif pointcloud_resolution is not None:
            current, _ = clean_cloud(
                current, subsampled, sor=None, resolution_m=pointcloud_resolution
            )
        cleaned.append(current)
    alignments = None
    if len(cleaned) > 1:
        unaligned = mlp_path.with_name(f"{mlp_path.stem}_unaligned.mlp")
        create_project(unaligned, cleaned)
        alignments = align_scans(unaligned, mlp_path)
    else:
        create_project(mlp_path, cleaned)
    return PreparedLidar(
        converted=converted, cleaned=tuple(cleaned), mlp_path=mlp_path, alignments=alignments
    )
