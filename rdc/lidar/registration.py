"""Step 8: register the reconstruction with the lidar (`--registration_method`).

The result is the original's pair of files: `matrix_thorough.txt`, the 4x4
similarity taking the reconstruction onto the lidar (the direction in which the
original registers, the reconstruction having fewer points), and `aligned.mlp`,
`lidar.mlp` moved by its inverse, so that the lidar lies in the cameras' frame.

- `simple`: robust point-to-plane ICP with scale (Sim3), coarse to fine, from
  the georegistered start (both clouds are already in the world frame), the
  reconstruction's cloud (`Thorough/georef_dense.ply`) cleaned by `--SOR` first; with
  `--pcl_util`, pcl_util's `CloudSOR` and `CloudRegistrator` do both (`rdc.lidar.pcl_util`);
- `eth3d`: the reconstruction and the scans aligned together as one multi-scan
  rigid ICP (ETH3D's ICPScanAligner), the reconstruction fixed; with `--eth3d`,
  ETH3D's `ICPScanAligner` itself (`rdc.lidar.eth3d`);
- `interactive`: the matrix is made by the user (e.g. with CloudCompare) and
  saved as `matrix_thorough.txt`; it is validated (4x4, invertible, a
  similarity) before use.

The registration reports its residual and inlier fraction and fails loudly when
they are implausible. With `--inspect_dataset`, the thorough model's frames are
drawn with the registered lidar (`rdc.gt.inspection`, `Workspace/inspection/1_registration`).

The step's function is `rdc.gt.step.run_lidar_registration`.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.formats.cloud_io import read_ply
from rdc.formats.meshlab import (
    add_meshes,
    load_project_cloud,
    read_project,
    read_transform,
    transform_project,
    write_project,
)
from rdc.frames import similarity_scale
from rdc.fsutil import atomic_path
from rdc.layout import Workspace
from rdc.lidar.align_scans import align_scans
from rdc.lidar.filtering import remove_statistical_outliers, sample_rows
from rdc.lidar.icp import IcpOptions, IcpResult, icp
from rdc.lidar.pcl_util import SimpleRegistration
from rdc.options import RegistrationMethod
from rdc.step_options import RegistrationStepOptions

logger = logging.getLogger(__name__)

MAX_REGISTRATION_POINTS = 2_000_000
"""The reconstruction's points the ICP uses at most, a random sample of them (the CPU
multi-view stereo's cloud of the small scene holds 16 million: the outlier removal's and
the ICP's cost grows with the points, for a similarity that 2 million give as well; the
time of all 16 million: docs/sfm_profile.md, "Figures behind some defaults of steps 4, 8
and 9")."""
MIN_INLIER_FRACTION = 0.3
"""Below, the clouds are not the same scene, or the start is too far off."""
MAX_SCALE_CHANGE = 0.2
"""The georegistration gives the scale within a few percent; more means a false match."""
SIMILARITY_TOLERANCE = 1e-3


def check_similarity(matrix: np.ndarray, path: Path) -> float:
    """Validate a 4x4 similarity (`s R | t`, last row 0 0 0 1); return its scale."""
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise RdcError("not a finite 4x4 matrix", path=path, fix="write 4 lines of 4 numbers")
    if not np.allclose(matrix[3], [0, 0, 0, 1], atol=1e-9):
        raise RdcError(
            f"the last row is {matrix[3].tolist()}, not 0 0 0 1",
            path=path,
            fix="save the transform of a rigid or similarity registration",
        )
    linear = matrix[:3, :3]
    det = np.linalg.det(linear)
    if det <= 0:
        raise RdcError(
            f"the matrix is not invertible or mirrors (determinant {det:.3g})",
            path=path,
            fix="save the registration matrix itself",
        )
    scale = similarity_scale(matrix)
    rotation = linear / scale
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=SIMILARITY_TOLERANCE):
        raise RdcError(
            "the matrix shears or scales unevenly: not a similarity",
            path=path,
            fix="register with a rigid or uniform-scale transform",
        )
    return scale


def write_registration(workspace: Workspace, matrix: np.ndarray) -> list[Path]:
    """`matrix_thorough.txt` (reconstruction -> lidar) and `aligned.mlp` (the lidar project
    taken into the reconstruction's frame)."""
    with atomic_path(workspace.matrix_thorough) as tmp:
        np.savetxt(tmp, matrix, fmt="%.17g")
    aligned = transform_project(read_project(workspace.lidar_mlp), matrix, inverse=True)
    write_project(aligned, workspace.aligned_mlp)
    return [workspace.matrix_thorough, workspace.aligned_mlp]


def _plausible(result: IcpResult) -> bool:
    return (
        result.inlier_fraction >= MIN_INLIER_FRACTION and abs(result.scale - 1) <= MAX_SCALE_CHANGE
    )


def _describe(result: IcpResult) -> str:
    return (
        f"scale {result.scale:.5f}, RMS residual {result.rms_residual_m:.3f} m, inliers "
        f"{100 * result.inlier_fraction:.0f} %"
    )


START_OFFSETS_M = (
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 4.0), (0.0, 0.0, -4.0),
    (4.0, 0.0, 0.0), (-4.0, 0.0, 0.0), (0.0, 4.0, 0.0), (0.0, -4.0, 0.0),
)  # fmt: skip
"""Starts of the ICP, as translations of the georegistered reconstruction (metres): the
georegistered start first, then shifts of twice the GPS noise (its bias; vertical first),
tried only while no start gives a plausible registration."""


def rdc_registration(
    reconstruction: Path,
    lidar_mlp: Path,
    sor: tuple[float, float],
    icp_options: IcpOptions | None = None,
) -> Callable[[np.ndarray], IcpResult]:
    """rdc's own registration from a start: `reconstruction` (a PLY) cleaned by `sor`, then
    robust point-to-plane ICP with scale onto the lidar clouds of `lidar_mlp` (`icp_options`,
    the defaults by default, with the scale on and every pair's normals accepted)."""
    k, std = sor
    cloud = read_ply(reconstruction)
    sample = cloud.select(sample_rows(len(cloud), MAX_REGISTRATION_POINTS))
    cleaned, removed = remove_statistical_outliers(sample, int(k), float(std))
    logger.info(
        "reconstruction cloud: %d of its %d points used, %d kept, %d outliers removed",
        len(sample),
        len(cloud),
        len(cleaned.xyz),
        removed.removed,
    )
    lidar = load_project_cloud(lidar_mlp).xyz.astype(np.float64)
    source = cleaned.xyz.astype(np.float64)
    options = replace(icp_options or IcpOptions(), with_scale=True, max_normal_angle_deg=None)
    return lambda start: icp(source, lidar, initial=start, options=options)


def register_simple(
    reconstruction: Path,
    lidar_mlp: Path,
    sor: tuple[float, float] = (10, 6.0),
    pcl_util: Path | None = None,
) -> np.ndarray:
    """ICP with scale of `reconstruction` (outliers removed by `sor`) onto the lidar clouds
    of `lidar_mlp` -- by pcl_util's CloudSOR and CloudRegistrator in the `pcl_util` build
    folder when given, else rdc's own -- from the georegistered start then shifted ones: the
    4x4 reconstruction -> lidar similarity; `RdcError` when no start gives a plausible one."""
    register: Callable[[np.ndarray], IcpResult]
    if pcl_util is not None:
        k, std = sor
        register = SimpleRegistration(pcl_util, reconstruction, lidar_mlp, int(k), float(std))
    else:
        register = rdc_registration(reconstruction, lidar_mlp, sor)
    tried = []
    for offset in START_OFFSETS_M:
        start = np.eye(4)
        start[:3, 3] = offset
        result = register(start)
        if _plausible(result):
            logger.info("registration: %s", _describe(result))
            return result.target_from_source
        logger.info(
            "registration from the start shifted by %s m implausible (%s): another start",
            offset,
            _describe(result),
        )
        tried.append(result)
    best = max(tried, key=lambda r: r.inlier_fraction)
    raise RdcError(
        f"the registration is implausible from every start (best: {_describe(best)}; at least "
        f"{100 * MIN_INLIER_FRACTION:.0f} % inliers and a scale within "
        f"{100 * MAX_SCALE_CHANGE:.0f} % of 1 expected)",
        path=reconstruction,
        fix="check the georegistration (GPS, --system) and the thorough model (steps 4, 5), or "
        "use --registration_method interactive with a matrix made by hand",
    )


def georegistration_figures(workspace: Workspace) -> str:
    """What the georeferenced model says of itself against its GPS positions, for a message."""
    from rdc.formats.colmap_model import read_model
    from rdc.formats.lists import read_georef
    from rdc.sfm.quality import model_quality, problems

    if not workspace.georef.is_dir() or not workspace.georef_txt.is_file():
        return "no georeferenced model with GPS positions to compare"
    rec = read_model(workspace.georef)
    names = [im.name for im in rec.images.values()]
    references = read_georef(workspace.georef_txt)
    quality = model_quality("the georeferenced model", rec, names, references)
    found = problems(quality, metric=True)
    verdict = " -- implausible: " + "; ".join(found) if found else " (plausible)"
    return quality.describe() + verdict


def register_eth3d(workspace: Workspace, eth3d: Path | None = None) -> np.ndarray:
    """The reconstruction as the first (fixed) scan of a multi-scan alignment (rigid), by
    ETH3D's ICPScanAligner in the `eth3d` build folder, else rdc's `align_scans`."""
    project = read_project(workspace.lidar_mlp)
    joint = add_meshes(project, [workspace.georef_dense_ply], start_index=0)
    joint_path = workspace.lidar_and_reconstruction_mlp
    write_project(joint, joint_path)
    aligned_path = workspace.lidar_and_reconstruction_aligned_mlp
    if eth3d is not None:  # ETH3D's ICPScanAligner (it may move the reconstruction)
        from rdc.lidar.eth3d import Eth3d

        Eth3d.of(eth3d).align_scans(joint_path, aligned_path)
    else:
        align_scans(joint_path, aligned_path)
    aligned = read_project(aligned_path)
    fixed, moved = aligned.meshes[0], aligned.meshes[1]
    before = project.meshes[0].project_from_mesh
    # lidar_from_reconstruction = lidar_from_mesh @ mesh_from_joint @ joint_from_reconstruction
    return before @ np.linalg.inv(moved.project_from_mesh) @ fixed.project_from_mesh


def register_interactive(workspace: Workspace) -> np.ndarray:
    """The matrix the user saves as `matrix_thorough.txt` (asked for on a terminal)."""
    path = workspace.matrix_thorough
    while not path.is_file():
        message = (
            f"Register {workspace.georef_dense_ply} (to align) onto the lidar clouds of "
            f"{workspace.lidar_mlp} (reference), e.g. with CloudCompare's ICP with scale, and "
            f"save the 4x4 matrix as {path}."
        )
        if not sys.stdin or not sys.stdin.isatty():
            raise RdcError("no registration matrix", path=path, fix=message)
        answer = input(f"{message}\nRetry? [Y/n] ").strip().lower()
        if answer not in ("", "y", "yes"):
            raise RdcError("no registration matrix", path=path, fix=message)
    matrix = read_transform(path)
    scale = check_similarity(matrix, path)
    logger.info("registration matrix from %s (scale %.5f)", path, scale)
    return matrix


def register_reconstruction(workspace: Workspace, options: RegistrationStepOptions) -> list[Path]:
    """The workspace's reconstruction cloud registered onto its lidar by
    `--registration_method`; writes `matrix_thorough.txt` and `aligned.mlp`."""
    for needed, step in ((workspace.lidar_mlp, 1), (workspace.georef_dense_ply, 7)):
        if not needed.is_file():
            raise RdcError("missing", path=needed, fix=f"run step {step} first")
    method = options.registration_method
    if method is RegistrationMethod.INTERACTIVE:
        matrix = register_interactive(workspace)
    elif method is RegistrationMethod.ETH3D:
        matrix = register_eth3d(workspace, options.eth3d)
    else:
        try:
            matrix = register_simple(
                workspace.georef_dense_ply, workspace.lidar_mlp, options.SOR, options.pcl_util
            )
        except RdcError as error:
            upstream = georegistration_figures(workspace)
            raise RdcError(f"{error.what}; upstream, {upstream}", fix=error.fix) from error
    check_similarity(matrix, workspace.matrix_thorough)
    return write_registration(workspace, matrix)
