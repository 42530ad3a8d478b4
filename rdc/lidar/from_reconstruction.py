"""Step 8 of `main_pipeline_no_lidar.py`: the reconstruction's own cloud in place of the lidar.

As the original's "Reconstruction cleaning" step: the cloud of step 7,
`Thorough/georef_dense.ply` (the dense cloud with CUDA, the sparse one
without), is cleaned by statistical outlier removal (`--SOR K STD`) and written
as `Workspace/Lidar/georef_dense_filtered.ply`. Steps 9 and 10 then read it as
they read the registered lidar:

- `aligned.mlp` lists that cloud with the identity transform (the cloud is
  already in the cameras' frame, the reconstruction's);
- `matrix_thorough.txt` is the identity: the reconstruction was georegistered
  (step 5), so its unit is the GPS's metre and no registration rescales it.

The depth maps are therefore metric only as far as the georegistration's scale
is right. The step logs an estimate of that scale's precision from the GPS
references (`georef.txt`) and the cameras of `Thorough/georef_full`: the
standard deviation of a least-squares scale given the cameras' distances to
their GPS positions and the spread of those positions (`ScaleCheck`). Without
enough GPS positions the model keeps its own arbitrary scale and the step says
so loudly.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rdc.errors import RdcError
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.meshlab import create_project
from rdc.fsutil import atomic_path
from rdc.lidar.filtering import remove_statistical_outliers

if TYPE_CHECKING:
    from rdc.layout import Workspace

logger = logging.getLogger(__name__)

MIN_GPS_REFERENCES = 3
"""As the georegistration (`rdc.sfm.align.georegister`): fewer leave the model unscaled."""


@dataclass(frozen=True)
class CloudPreparation:
    """What `prepare_reconstruction_cloud` wrote and kept.

    Attributes:
        cloud: the filtered PLY (`Workspace/Lidar/georef_dense_filtered.ply`).
        aligned_mlp: the project listing it with the identity transform.
        matrix: `matrix_thorough.txt`, the identity.
        points_in: points of the reconstruction's cloud.
        points_kept: points left after the outlier removal.
    """

    cloud: Path
    aligned_mlp: Path
    matrix: Path
    points_in: int
    points_kept: int

    @property
    def outputs(self) -> list[Path]:
        return [self.cloud, self.aligned_mlp, self.matrix]


def write_identity_matrix(path: Path) -> Path:
    """`matrix_thorough.txt` for a cloud already in the reconstruction's (metric) frame."""
    with atomic_path(path) as tmp:
        np.savetxt(tmp, np.eye(4), fmt="%.17g")
    return path


def prepare_reconstruction_cloud(
    reconstruction_ply: Path,
    output_ply: Path,
    aligned_mlp: Path,
    matrix_path: Path,
    sor: tuple[float, float],
) -> CloudPreparation:
    """SOR-filter `reconstruction_ply` into `output_ply`; write the identity project and matrix."""
    if not reconstruction_ply.is_file():
        raise RdcError(
            "no reconstruction point cloud",
            path=reconstruction_ply,
            fix="run step 7 (densification) first",
        )
    cloud = read_ply(reconstruction_ply)
    k, std = sor
    if k < 1 or std <= 0:
        raise RdcError(
            f"--SOR {k:g} {std:g}: expected at least 1 neighbour and a positive deviation",
            fix="pass e.g. --SOR 10 6",
        )
    cleaned, result = remove_statistical_outliers(cloud, int(k), float(std))
    if len(cleaned.xyz) == 0:
        raise RdcError(
            "the reconstruction's cloud is empty after outlier removal",
            path=reconstruction_ply,
            fix="check the reconstruction (steps 4 to 7)",
        )
    logger.info(
        "reconstruction cloud as ground truth: %d of %d points kept (SOR k=%d std=%g removed %d)",
        len(cleaned.xyz),
        len(cloud.xyz),
        int(k),
        std,
        result.removed,
    )
    write_ply(output_ply, cleaned, comments=[f"rdc: {reconstruction_ply.name} after SOR"])
    create_project(aligned_mlp, [output_ply])
    write_identity_matrix(matrix_path)
    return CloudPreparation(
        cloud=output_ply,
        aligned_mlp=aligned_mlp,
        matrix=matrix_path,
        points_in=len(cloud.xyz),
        points_kept=len(cleaned.xyz),
    )


MAXWELL_MEDIAN = 1.5382
"""Median of the norm of a 3D vector of independent N(0, 1) coordinates."""


@dataclass(frozen=True)
class ScaleCheck:
    """How well the georegistered cameras match their GPS positions.

    Attributes:
        references: cameras of the model that have a GPS position.
        median_error_m: median distance between those cameras and their GPS positions.
        extent_m: the largest distance between two of those GPS positions.
        spread_m: root of the sum of the squared distances of the GPS positions to their mean.
    """

    references: int
    median_error_m: float
    extent_m: float
    spread_m: float

    @property
    def relative_precision(self) -> float:
        """The standard deviation of the fitted scale, relative.

        For a least-squares similarity from positions with independent noise of
        `sigma` metres a coordinate, the scale's deviation is `sigma / spread`;
        `sigma` is estimated robustly from the median error.
        """
        sigma = self.median_error_m / MAXWELL_MEDIAN
        return sigma / self.spread_m if self.spread_m > 0 else float("inf")


def check_georegistration(workspace: Workspace) -> ScaleCheck | None:
    """The georegistered model's cameras against `georef.txt`; None without a model or GPS."""
    from rdc.formats.colmap_model import read_model
    from rdc.formats.lists import read_georef

    model = workspace.georef_full if workspace.georef_full.exists() else workspace.georef
    if not workspace.georef_txt.is_file() or not model.exists():
        return None
    references = read_georef(workspace.georef_txt)
    rec = read_model(model)
    pairs = [
        (np.asarray(image.projection_center()), references[image.name])
        for image in rec.images.values()
        if image.has_pose and image.name in references
    ]
    if not pairs:
        return ScaleCheck(0, float("nan"), 0.0, 0.0)
    cameras = np.array([p[0] for p in pairs], dtype=np.float64)
    gps = np.array([p[1] for p in pairs], dtype=np.float64)
    errors = np.linalg.norm(cameras - gps, axis=1)
    extent = float(np.max(np.linalg.norm(gps[:, None] - gps[None], axis=2)))
    spread = float(np.sqrt(np.sum((gps - gps.mean(axis=0)) ** 2)))
    return ScaleCheck(len(pairs), float(np.median(errors)), extent, spread)


def log_scale(check: ScaleCheck | None) -> None:
    """Say how far the depth maps are in metres (module docstring)."""
    if check is None or check.references < MIN_GPS_REFERENCES:
        found = 0 if check is None else check.references
        logger.warning(
            "no lidar and %d georeferenced cameras (at least %d needed): the reconstruction "
            "keeps its own arbitrary scale, so the depth maps and poses are NOT in metres",
            found,
            MIN_GPS_REFERENCES,
        )
        return
    logger.warning(
        "no lidar: the depth maps are in metres only as far as the georegistration's scale is "
        "right; %d cameras are %.2f m (median) from their GPS positions, which span %.1f m: "
        "the scale is known to about %.2f %% (one standard deviation)",
        check.references,
        check.median_error_m,
        check.extent_m,
        100 * check.relative_precision,
    )
