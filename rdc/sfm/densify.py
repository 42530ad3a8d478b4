"""Step 7: the reconstruction's point cloud, `Thorough/georef_dense.ply` and its `.vis`.

`--dense_method auto` (the default): with CUDA (a `--colmap` executable built with
CUDA, or a CUDA build of pycolmap) this is the original's densification: images
undistorted into `Thorough/dense`, patch-match stereo with geometric consistency
(`--stereo_min_depth`, `--stereo_max_depth`), and stereo fusion. Without CUDA, as on
a plain CPU machine, it is rdc's multi-view stereo on the CPU (`rdc.sfm.cpu_mvs`:
semi-global matching of each image with its `--dense_neighbours`, a geometric
consistency filter, and fusion as COLMAP's; `--dense_max_image_size`,
`--dense_fusion_stride`, `--dense_min_consistent`, `--dense_max_depth_error`,
`--dense_max_reproj_error`), its depth maps kept in `Thorough/dense/cpu_mvs` while it
runs. With a lidar the cloud only places it (step 8: 2 million of its points) and tells
where its points were seen from (step 9: 4 million), so one pixel in 2 x 2 of each depth
map is fused; `main_pipeline_no_lidar.py`, whose ground truth this cloud is, fuses every
pixel. `--dense_method cpu` runs that even with CUDA. `--dense_method sparse`, or CPU
stereo that fused no point, gives every triangulated point of `Thorough/georef_full` (the
thorough points plus those each video's low-fps mapping added), with normals pointing to
the mean of the cameras that see it. Each is written in the same PLY + VIS form; the log
says which was used.

`.vis` image indices are positions among the registered images of `georef_full` sorted by
image id (as in a COLMAP dense workspace built from it).
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import write_ply
from rdc.formats.colmap_model import read_model
from rdc.formats.vis import Visibility, write_vis
from rdc.fsutil import atomic_path
from rdc.layout import Workspace
from rdc.options import DenseMethod
from rdc.sfm.colmap_backend import ColmapBackend, supports_patch_match
from rdc.sfm.cpu_mvs import MvsSettings, dense_cloud
from rdc.sfm.native_log import native_output_to_log
from rdc.step_options import DensificationStepOptions, RebuildStepOptions

logger = logging.getLogger(__name__)

MAX_IMAGE_SIZE = 1000
"""The original's `image_undistorter --max_image_size 1000`."""
FUSION_STRIDE_WITH_LIDAR = 2
"""`--dense_fusion_stride`'s default where a lidar is the ground truth. On the small demo
the ground truth came out as with every pixel fused (median error 0.135 % both, the
registration's scale 0.99979 against 0.99977), 6.5 million points instead of 16.2, the
step a quarter shorter, one setting after the other (docs/sfm_profile.md, "Step 7's fusion
on every second pixel and beside its depth maps")."""
FUSION_STRIDE_AS_GROUND_TRUTH = 1
"""Its default where the cloud is the ground truth (`main_pipeline_no_lidar.py`)."""
NEIGHBOURS_WITH_LIDAR = 3
"""`--dense_neighbours`' default where a lidar is the ground truth (4 where the cloud is).
On the small demo step 7 took a quarter less time, median error 0.133 % against 0.135 %,
outliers 0.156 % against 0.151 %; small seed 1: 0.167 % against 0.161 %, outliers 0.148 %
both; tiny seeds 0, 1 and 2: 0.209, 0.367 and 0.413 % against 0.221, 0.460 and 0.426 %
(docs/sfm_profile.md, "Step 6's next video beside its registration; step 7's cloud from 3
neighbours")."""
NEIGHBOURS_AS_GROUND_TRUTH = 4


def sparse_cloud(rec: pycolmap.Reconstruction) -> tuple[PointCloud, Visibility]:
    """Every 3D point of `rec`, its colour, a normal towards its cameras, and its visibility."""
    registered = sorted(rec.reg_image_ids())
    index_of = {image_id: i for i, image_id in enumerate(registered)}
    centres = {i: rec.images[i].projection_center() for i in registered}
    points = list(rec.points3D.values())
    xyz = np.array([p.xyz for p in points], dtype=np.float64).reshape(-1, 3)
    colors = np.array([p.color for p in points], dtype=np.uint8).reshape(-1, 3)
    normals = np.zeros_like(xyz)
    offsets = np.zeros(len(points) + 1, dtype=np.int64)
    indices: list[int] = []
    for n, point in enumerate(points):
        seen = sorted({e.image_id for e in point.track.elements if e.image_id in index_of})
        indices.extend(index_of[i] for i in seen)
        offsets[n + 1] = len(indices)
        if seen:
            towards = np.mean([centres[i] for i in seen], axis=0) - point.xyz
            normals[n] = towards / max(np.linalg.norm(towards), 1e-12)
    cloud = PointCloud(xyz.astype(np.float32), colors=colors, normals=normals.astype(np.float32))
    return cloud, Visibility(offsets, np.asarray(indices, dtype=np.uint32))


def _dense_by_colmap(
    workspace: Workspace, executable: Path, depth_range: tuple[float, float]
) -> None:
    logger.info("densification: patch-match stereo on CUDA by %s", executable)
    ColmapBackend(executable).dense_cloud(
        workspace.georef_full,
        workspace.colmap_img_root,
        workspace.dense,
        workspace.georef_dense_ply,
        depth_min=depth_range[0],
        depth_max=depth_range[1],
        max_image_size=MAX_IMAGE_SIZE,
    )


def patch_match_options(min_depth: float, max_depth: float) -> pycolmap.PatchMatchOptions:
    """The original's `patch_match_stereo` settings: geometric consistency, depths from
    `--stereo_min_depth` to `--stereo_max_depth` (metres: the model is georeferenced), images
    at most `MAX_IMAGE_SIZE` pixels (the size they were undistorted to)."""
    stereo = pycolmap.PatchMatchOptions()
    stereo.geom_consistency = True
    stereo.depth_min = min_depth
    stereo.depth_max = max_depth
    stereo.max_image_size = MAX_IMAGE_SIZE
    return stereo


def _cuda_failed(what: str, error: Exception, dense: Path) -> RdcError:
    return RdcError(
        f"step 7 (densification): {what} of this CUDA build of pycolmap failed: "
        f"{type(error).__name__}: {error}",
        path=dense,
        fix="install the CPU build of pycolmap (pip install pycolmap; step 7 then makes the "
        "sparse cloud), or give --colmap a COLMAP built with CUDA, which step 7 uses instead",
    )


def _dense(workspace: Workspace, depth_range: tuple[float, float]) -> None:
    """The original's densification by a CUDA pycolmap; `RdcError` when its patch-match
    stereo or fusion fails (no cloud or `.vis` is left half-written)."""
    logger.info("densification: patch-match stereo on CUDA (pycolmap)")
    with native_output_to_log():
        if workspace.dense.exists():
            shutil.rmtree(workspace.dense)
        undistort = pycolmap.UndistortCameraOptions()
        undistort.max_image_size = MAX_IMAGE_SIZE
        pycolmap.undistort_images(
            workspace.dense,
            workspace.georef_full,
            workspace.colmap_img_root,
            output_type="COLMAP",
            undistort_options=undistort,
        )
        try:
            pycolmap.patch_match_stereo(
                workspace.dense,
                options=patch_match_options(*depth_range),
            )
        except (ValueError, RuntimeError) as error:  # a CPU build: "requires CUDA"
            raise _cuda_failed("patch-match stereo", error, workspace.dense) from error
        with atomic_path(workspace.georef_dense_ply) as tmp:
            vis = Path(f"{tmp}.vis")
            try:
                pycolmap.stereo_fusion(
                    tmp, workspace.dense, input_type="geometric", output_type="PLY"
                )
            except (ValueError, RuntimeError) as error:
                vis.unlink(missing_ok=True)
                raise _cuda_failed("stereo fusion", error, workspace.dense) from error
        vis.replace(Path(f"{workspace.georef_dense_ply}.vis"))


def mvs_settings(
    options: DensificationStepOptions | RebuildStepOptions, *, ground_truth: bool = False
) -> MvsSettings:
    """The CPU multi-view stereo's settings from a step's options; `ground_truth`: the
    cloud will be the ground truth (no lidar), which sets the defaults of
    `--dense_fusion_stride` and `--dense_neighbours`."""

    def chosen(value: int | None, with_lidar: int, as_ground_truth: int) -> int:
        if value is not None:
            return value
        return as_ground_truth if ground_truth else with_lidar

    neighbours = chosen(options.dense_neighbours, NEIGHBOURS_WITH_LIDAR, NEIGHBOURS_AS_GROUND_TRUTH)
    if options.dense_min_consistent > neighbours:
        raise RdcError(
            f"--dense_min_consistent {options.dense_min_consistent} asks more neighbours to "
            f"agree than the {neighbours} each image is matched with (--dense_neighbours)",
            fix=f"lower --dense_min_consistent to {neighbours} or less, or raise "
            "--dense_neighbours",
        )
    return MvsSettings(
        max_image_size=options.dense_max_image_size,
        fusion_stride=chosen(
            options.dense_fusion_stride, FUSION_STRIDE_WITH_LIDAR, FUSION_STRIDE_AS_GROUND_TRUTH
        ),
        neighbours=neighbours,
        min_consistent=options.dense_min_consistent,
        max_depth_error=options.dense_max_depth_error,
        max_reproj_error=options.dense_max_reproj_error,
        min_depth=options.stereo_min_depth,
        max_depth=options.stereo_max_depth,
    )


def _cpu_cloud(
    workspace: Workspace, rec: pycolmap.Reconstruction, settings: MvsSettings
) -> tuple[PointCloud, Visibility]:
    logger.info(
        "densification: multi-view stereo on the CPU, %d registered images at most %d pixels, "
        "%d neighbours each",
        rec.num_reg_images(), settings.max_image_size, settings.neighbours,
    )  # fmt: skip
    work = workspace.dense / "cpu_mvs"
    try:
        return dense_cloud(rec, workspace.colmap_img_root, workspace.mask_of, work, settings)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def densify(
    workspace: Workspace,
    colmap: Path | None,
    depth_range: tuple[float, float],
    *,
    method: DenseMethod = DenseMethod.AUTO,
    mvs: MvsSettings | None = None,
) -> list[Path]:
    """The cloud of the workspace's `georef_full` by `method` (module docstring): with
    `auto`, dense by the CUDA `colmap` executable or a CUDA pycolmap (patch-match stereo
    between the depths of `depth_range`, metres), else by the CPU multi-view stereo
    (`mvs`, defaults with `depth_range` when None); the PLY and its `.vis`."""
    if not workspace.georef_full.is_dir():
        raise RdcError("no georef_full model", path=workspace.georef_full, fix="run step 6 first")
    vis_path = Path(f"{workspace.georef_dense_ply}.vis")
    if method is DenseMethod.AUTO and colmap is not None and supports_patch_match(colmap):
        _dense_by_colmap(workspace, Path(colmap), depth_range)
        return [workspace.georef_dense_ply, vis_path]
    if method is DenseMethod.AUTO and pycolmap.has_cuda:
        _dense(workspace, depth_range)
        return [workspace.georef_dense_ply, vis_path]
    if method is DenseMethod.AUTO and colmap is not None:
        logger.warning("%s has no CUDA: it cannot run patch_match_stereo", colmap)
    rec = read_model(workspace.georef_full)
    if rec.num_points3D() == 0:
        raise RdcError(
            "georef_full has no 3D points", path=workspace.georef_full, fix="redo steps 4 to 6"
        )
    cloud = visibility = None
    if method is not DenseMethod.SPARSE:
        settings = mvs or MvsSettings(min_depth=depth_range[0], max_depth=depth_range[1])
        cloud, visibility = _cpu_cloud(workspace, rec, settings)
        if len(cloud.xyz) == 0:
            logger.warning("CPU multi-view stereo fused no point: the sparse cloud instead")
            cloud = visibility = None
        else:
            comment = "rdc CPU multi-view stereo of georef_full"
    if cloud is None or visibility is None:
        cloud, visibility = sparse_cloud(rec)
        comment = "rdc sparse cloud of georef_full"
        if method is DenseMethod.SPARSE:
            logger.info("densification: the %d sparse points of georef_full", len(cloud.xyz))
        else:
            logger.warning(
                "densification: no CUDA, so no patch-match stereo; the cloud is the %d sparse "
                "points of georef_full",
                len(cloud.xyz),
            )
    write_vis(vis_path, visibility)
    write_ply(workspace.georef_dense_ply, cloud, comments=[comment])
    return [workspace.georef_dense_ply, vis_path]
