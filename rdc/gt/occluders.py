"""Step 9's work: the occluders of a workspace, made from its aligned lidar and its
reconstruction, as the original's guide step 13 (the step's function is
`rdc.gt.step.run_occlusion_mesh`; `picture_localization.py --rebuild_occlusion_mesh`
calls `occlusion_mesh` too). `occlusion_mesh` does, one function each:

1. `lidar_normals`: normals of the aligned lidar (`rdc.lidar.normals`), oriented towards
   the cameras that see each point when the dense cloud's visibility is there (each
   lidar point takes the mean camera centre of its nearest reconstructed point), else
   upwards; written as `Workspace/Lidar/lidar_with_normals.ply`;
2. `lidar_visibility`: the lidar voxel-subsampled at `--mesh_resolution`, with the
   visibility of its nearest reconstructed point (`CreateVisFile`), as
   `Thorough/dense/fused.ply` + `fused.ply.vis` (what `delaunay_mesher` reads); with
   `--pcl_util`, pcl_util's `CreateVisFile` writes them and the mesh is made from the
   cloud it wrote (`rdc.lidar.pcl_util`);
3. `mesh_lidar`: the occlusion mesh: with `--colmap`, COLMAP's `delaunay_mesher` on that
   folder; otherwise a Poisson mesh of the subsampled lidar, trimmed where it has no
   lidar support (`rdc.gt.occlusion_mesh`);
4. `lidar_splats`: with `--splats`, ETH3D's splats (`rdc.gt.splats`, with its corner test);
5. `splat_reconstruction`: unless `--no_reconstruction_splats`, splats of the
   reconstruction's triangulated points (`georef_full`'s, bundle-adjusted, seen by
   `RECONSTRUCTION_MIN_VIEWS` images or more; not the dense cloud's, whose stray points in
   front of a surface would hide its lidar points) that no lidar point and no part of the
   mesh is within 2 x `--splat_threshold` of: the surfaces the airborne scan missed (under
   an arch, a pole's side) still occlude what is behind them
   (`Workspace/Lidar/reconstruction_splats.ply`).

The `.vis` image indices are taken, as in a COLMAP dense workspace, as the
positions of the images among the registered images of `Thorough/georef_full`
sorted by image id.

`occluders` reads the occluders back for the ground truth (step 10, `rdc.gt.depth`).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pycolmap
from scipy.spatial import cKDTree

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply, write_ply
from rdc.formats.colmap_model import read_model
from rdc.formats.mesh import TriangleMesh, read_mesh, write_mesh
from rdc.formats.meshlab import load_project_cloud
from rdc.formats.vis import Visibility, read_vis, write_vis
from rdc.gt.distance import MeshDistance
from rdc.gt.eth3d import Eth3d, eth3d_normals, eth3d_splats
from rdc.gt.occlusion_mesh import (
    delaunay_occlusion_mesh,
    poisson_occlusion_mesh,
    write_oriented_points,
)
from rdc.gt.splats import create_splats, reconstruction_splats
from rdc.layout import Workspace
from rdc.lidar.filtering import sample_rows, voxel_means
from rdc.lidar.normals import estimate_normals
from rdc.lidar.pcl_util import CREATE_VIS_FILE, check_programs, create_vis_file
from rdc.sfm.colmap_backend import supports_delaunay_meshing
from rdc.sfm.densify import sparse_cloud

if TYPE_CHECKING:
    from rdc.step_options import OcclusionStepOptions

logger = logging.getLogger(__name__)

FUSED = "fused.ply"
MAX_VISIBILITY_POINTS = 4_000_000
"""The reconstructed points the lidar's viewpoints and visibility come from at most, a random
sample (the CPU multi-view stereo's cloud of the small scene holds 16 million, 2.4 cm apart
in the median: their trees cost time that grows with the points, for a visibility
transferred at `--mesh_resolution`, 0.2 m, that a sample gives as well;
docs/sfm_profile.md, "Figures behind some defaults of steps 4, 8 and 9")."""
RECONSTRUCTION_MIN_VIEWS = 3
"""Reconstructed points seen by fewer images are not trusted to occlude."""


def camera_centres(model_path: Path) -> np.ndarray:
    """(I, 3) world centres of a model's registered images by image id (the `.vis` order)."""
    reconstruction = pycolmap.Reconstruction(model_path)
    centres = [
        reconstruction.images[image_id].projection_center()
        for image_id in sorted(reconstruction.reg_image_ids())
    ]
    return np.array(centres, dtype=np.float64).reshape(-1, 3)


def mean_viewpoints(visibility: Visibility, centres: np.ndarray) -> np.ndarray:
    """(N, 3) mean centre of the cameras that see each point; NaN where none is known."""
    indices = visibility.image_indices.astype(np.int64)
    known = indices < len(centres)
    if not known.all():
        logger.warning(
            "%d visibility entries name images beyond the model's %d: ignored",
            int((~known).sum()),
            len(centres),
        )
    counts = np.diff(visibility.offsets)
    row = np.repeat(np.arange(len(visibility)), counts)
    weight = known.astype(np.float64)
    safe = np.where(known, indices, 0)
    n = len(visibility)
    total = np.bincount(row, weights=weight, minlength=n)
    sums = np.column_stack(
        [np.bincount(row, weights=centres[safe, i] * weight, minlength=n) for i in range(3)]
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / total[:, None]


def lidar_viewpoints(
    lidar_xyz: np.ndarray, dense_xyz: np.ndarray, dense_views: np.ndarray
) -> np.ndarray:
    """(N, 3) viewpoint of each lidar point: its nearest dense point's, else far above it."""
    tree = cKDTree(np.asarray(dense_xyz, dtype=np.float64))
    _, nearest = tree.query(np.asarray(lidar_xyz, dtype=np.float64), k=1, workers=-1)
    views = dense_views[nearest]
    unknown = ~np.isfinite(views).all(axis=1)
    views[unknown] = lidar_xyz[unknown] + np.array([0.0, 0.0, 1000.0])
    return views


def pcl_util_lidar(
    workspace: Workspace, xyz: np.ndarray, normals: np.ndarray, *, eth3d: bool
) -> Path:
    """The lidar with the normals step 9 uses, as a file for pcl_util's CreateVisFile:
    `lidar_with_normals.ply`, except with `--eth3d`, whose file keeps NormalEstimator's
    orientation (then a copy oriented as rdc orients them, `lidar_for_vis.ply`)."""
    if not eth3d:
        return workspace.lidar_with_normals
    write_ply(workspace.lidar_for_vis, PointCloud(xyz=xyz, normals=normals))
    return workspace.lidar_for_vis


@dataclass(frozen=True)
class ReconstructedPoints:
    """The reconstruction's dense points (a sample of `MAX_VISIBILITY_POINTS` at most) and
    the images that see each: where the lidar's viewpoints and visibility come from."""

    xyz: np.ndarray
    """(N, 3) float64."""
    visibility: Visibility


def reconstructed_points(dense_path: Path) -> ReconstructedPoints | None:
    """The points of `dense_path` (`Thorough/georef_dense.ply`) and their visibility (its
    `.vis`), sampled; None, with a warning, when either file is missing."""
    dense_vis_path = Path(f"{dense_path}.vis")
    if not (dense_path.exists() and dense_vis_path.exists()):
        logger.warning(
            "no %s (+ .vis): normals oriented upwards, no visibility transfer", dense_path
        )
        return None
    dense_xyz = read_ply(dense_path).xyz
    dense_vis = read_vis(dense_vis_path, expected_points=len(dense_xyz))
    rows = sample_rows(len(dense_xyz), MAX_VISIBILITY_POINTS)
    if len(rows) < len(dense_xyz):
        logger.info(
            "%d of the %d reconstructed points give the lidar its viewpoints and visibility",
            len(rows),
            len(dense_xyz),
        )
        dense_xyz, dense_vis = dense_xyz[rows], dense_vis.take(rows)
    return ReconstructedPoints(dense_xyz.astype(np.float64), dense_vis)


def occlusion_mesh(workspace: Workspace, opts: OcclusionStepOptions) -> list[Path]:
    """Lidar normals, visibility transfer, occlusion mesh, splats (module docstring), from
    the workspace's aligned lidar and reconstruction; the paths written."""
    if opts.pcl_util is not None:
        check_programs(opts.pcl_util, CREATE_VIS_FILE)  # before any work
    eth3d = Eth3d.of(opts.eth3d) if opts.eth3d is not None else None
    cloud = load_project_cloud(workspace.aligned_mlp)
    dense = reconstructed_points(workspace.georef_dense_ply)
    model = workspace.georef_full if workspace.georef_full.exists() else workspace.georef

    normals = lidar_normals(workspace, opts, cloud, dense, model, eth3d)
    outputs = [workspace.lidar_with_normals]
    sub_xyz, sub_normals, written = lidar_visibility(
        workspace, opts, cloud.xyz, normals, dense, eth3d
    )
    outputs += written
    mesh = mesh_lidar(workspace, opts, sub_xyz, sub_normals, dense)
    outputs.append(workspace.occlusion_mesh)

    @functools.cache
    def mesh_distance() -> MeshDistance | None:
        """The mesh's distance index, built once for both kinds of splats."""
        return MeshDistance(mesh) if len(mesh) else None

    if opts.splats:
        outputs.append(
            lidar_splats(workspace, opts, cloud.xyz, normals, mesh, mesh_distance, eth3d)
        )
    outputs += splat_reconstruction(workspace, opts, model, cloud.xyz, mesh, mesh_distance)
    return outputs


def lidar_normals(
    workspace: Workspace,
    opts: OcclusionStepOptions,
    cloud: PointCloud,
    dense: ReconstructedPoints | None,
    model: Path,
    eth3d: Eth3d | None,
) -> np.ndarray:
    """Substep 1: the normals of the aligned lidar `cloud`, oriented towards the cameras
    that see each point (when `dense` and `model` are there, else upwards), written with
    the lidar as `lidar_with_normals.ply` (by ETH3D's NormalEstimator with `--eth3d`)."""
    xyz = cloud.xyz
    viewpoints = None
    if dense is not None and model.exists():
        views = mean_viewpoints(dense.visibility, camera_centres(model))
        viewpoints = lidar_viewpoints(xyz, dense.xyz, views)
    logger.info("normals of %d lidar points (%s)", len(xyz), opts.normals_method.value)
    if eth3d is not None:  # ETH3D's NormalEstimator writes lidar_with_normals.ply
        return eth3d_normals(
            eth3d,
            workspace,
            xyz,
            viewpoints,
            method=opts.normals_method,
            radius_m=opts.normals_radius,
            neighbours=opts.normals_neighbours,
        )
    normals = estimate_normals(
        xyz,
        method=opts.normals_method.value,
        k=opts.normals_neighbours,
        radius_m=opts.normals_radius,
        viewpoints=viewpoints,
    )
    write_ply(
        workspace.lidar_with_normals,
        PointCloud(xyz=xyz, colors=cloud.colors, intensity=cloud.intensity, normals=normals),
    )
    return normals


def transfer_visibility(
    source_xyz: np.ndarray, source: Visibility, target_xyz: np.ndarray
) -> tuple[Visibility, np.ndarray]:
    """Give each target point the visibility of its nearest source point (`CreateVisFile`).

    Both clouds in the same frame (metres). Returns the target's visibility and
    (M,) float64 distance from each target point to the source point it took it from.
    """
    if len(source_xyz) != len(source):
        raise ValueError(f"{len(source_xyz)} source points but {len(source)} visibility rows.")
    if len(source_xyz) == 0:
        raise RdcError("the reconstructed cloud is empty: no visibility to transfer")
    tree = cKDTree(np.asarray(source_xyz, dtype=np.float64))
    distance, nearest = tree.query(np.asarray(target_xyz, dtype=np.float64), k=1, workers=-1)
    return source.take(nearest), distance


def lidar_visibility(
    workspace: Workspace,
    opts: OcclusionStepOptions,
    xyz: np.ndarray,
    normals: np.ndarray,
    dense: ReconstructedPoints | None,
    eth3d: Eth3d | None,
) -> tuple[np.ndarray, np.ndarray, list[Path]]:
    """Substep 2: the lidar subsampled at `--mesh_resolution` (points and normals, as
    `fused.ply` holds them) and, when `dense` is there, its visibility transferred from the
    reconstructed points: `Thorough/dense/fused.ply` + `.vis`, by pcl_util's CreateVisFile
    with `--pcl_util`; the points, normals and paths written."""
    sub_xyz, sub_normals, _ = voxel_means(xyz, opts.mesh_resolution, normals)
    assert sub_normals is not None
    # the mesh is made from the points as fused.ply holds them (float32), whoever writes it
    sub_xyz = sub_xyz.astype(np.float32).astype(np.float64)
    sub_normals = sub_normals.astype(np.float32).astype(np.float64)
    fused = workspace.dense / FUSED
    if dense is not None and opts.pcl_util is not None:
        # pcl_util's CreateVisFile writes fused.ply + .vis; the mesh is made from what it wrote
        sub_xyz, sub_normals = create_vis_file(
            opts.pcl_util,
            workspace.georef_dense_ply,
            pcl_util_lidar(workspace, xyz, normals, eth3d=eth3d is not None),
            fused,
            opts.mesh_resolution,
        )
        return sub_xyz, sub_normals, [fused, Path(f"{fused}.vis")]
    if dense is not None:
        sub_vis, distance = transfer_visibility(dense.xyz, dense.visibility, sub_xyz)
        logger.info(
            "visibility of %d lidar points (at %g m) from %d reconstructed points, "
            "median distance %.3f m",
            len(sub_xyz),
            opts.mesh_resolution,
            len(dense.xyz),
            float(np.median(distance)),
        )
        write_oriented_points(fused, sub_xyz, sub_normals)
        write_vis(Path(f"{fused}.vis"), sub_vis)
        return sub_xyz, sub_normals, [fused, Path(f"{fused}.vis")]
    return sub_xyz, sub_normals, []


def mesh_lidar(
    workspace: Workspace,
    opts: OcclusionStepOptions,
    sub_xyz: np.ndarray,
    sub_normals: np.ndarray,
    dense: ReconstructedPoints | None,
) -> TriangleMesh:
    """Substep 3: the occlusion mesh, `Workspace/Lidar/occlusion_mesh.ply`: COLMAP's
    `delaunay_mesher` on `Thorough/dense` with a `--colmap` that has it, else a Poisson
    mesh of the subsampled lidar."""
    use_delaunay = opts.colmap is not None and supports_delaunay_meshing(opts.colmap)
    if opts.colmap is not None and not use_delaunay:
        logger.warning(
            "%s cannot run delaunay_mesher (a COLMAP built without CGAL, as Debian's): the "
            "occlusion mesh is a Poisson mesh instead",
            opts.colmap,
        )
    if use_delaunay:
        assert opts.colmap is not None
        if dense is None:
            raise RdcError(
                "COLMAP's delaunay_mesher needs the dense cloud's visibility",
                path=Path(f"{workspace.georef_dense_ply}.vis"),
                fix="run step 7 (densification) first, or leave --colmap out for Poisson meshing",
            )
        mesh = delaunay_occlusion_mesh(Path(opts.colmap), workspace.dense, workspace.occlusion_mesh)
    else:
        mesh = poisson_occlusion_mesh(sub_xyz, sub_normals, opts.mesh_resolution)
        write_mesh(workspace.occlusion_mesh, mesh)
    logger.info("occlusion mesh: %d triangles", len(mesh))
    return mesh


def lidar_splats(
    workspace: Workspace,
    opts: OcclusionStepOptions,
    xyz: np.ndarray,
    normals: np.ndarray,
    mesh: TriangleMesh,
    mesh_distance: Callable[[], MeshDistance | None],
    eth3d: Eth3d | None,
) -> Path:
    """Substep 4 (`--splats`): the splats of the lidar points the mesh misses,
    `Workspace/Lidar/splats.ply` (by ETH3D's SplatCreator with `--eth3d`)."""
    if eth3d is not None:  # ETH3D's SplatCreator writes splats.ply
        splats = eth3d_splats(eth3d, workspace, opts.splat_threshold, opts.effective_max_splat_size)
    else:
        splats = create_splats(
            xyz,
            normals,
            mesh,
            opts.splat_threshold,
            opts.effective_max_splat_size,
            corner_test=True,
            distance=mesh_distance(),
        )
        write_mesh(workspace.splats, splats)
    logger.info("%d splats", len(splats) // 2)
    return workspace.splats


def splat_reconstruction(
    workspace: Workspace,
    opts: OcclusionStepOptions,
    model: Path,
    xyz: np.ndarray,
    mesh: TriangleMesh,
    mesh_distance: Callable[[], MeshDistance | None],
) -> list[Path]:
    """Substep 5 (unless `--no_reconstruction_splats`): splats of the trusted points of
    `model` that neither the lidar `xyz` nor the mesh is near,
    `Workspace/Lidar/reconstruction_splats.ply` (removed first, in any case); the path
    written, if any."""
    workspace.reconstruction_splats.unlink(missing_ok=True)
    if not opts.reconstruction_splats:
        return []
    if not model.exists():
        logger.warning("no reconstruction %s: no reconstruction splats", model)
        return []
    points, visibility = sparse_cloud(read_model(model))
    trusted = visibility.counts >= RECONSTRUCTION_MIN_VIEWS
    extra = reconstruction_splats(
        points.xyz[trusted].astype(np.float64),
        mean_viewpoints(visibility, camera_centres(model))[trusted],
        xyz,
        mesh,
        2 * opts.splat_threshold,
        opts.effective_max_splat_size,
        distance=mesh_distance(),
    )
    write_mesh(workspace.reconstruction_splats, extra)
    logger.info("%d reconstruction splats", len(extra) // 2)
    return [workspace.reconstruction_splats]


# ------------------------------------------------------------------ read by step 10


def occluders(
    workspace: Workspace, *, splats: bool, reconstruction_splats: bool
) -> list[TriangleMesh]:
    """The occlusion mesh, plus the splats when `--splats`, plus the reconstruction splats."""
    meshes = [read_mesh(workspace.occlusion_mesh)]
    if reconstruction_splats and workspace.reconstruction_splats.exists():
        meshes.append(read_mesh(workspace.reconstruction_splats))
    if splats:
        if not workspace.splats.exists():
            raise RdcError(
                "--splats is set but there are no splats",
                path=workspace.splats,
                fix="run step 9 again with --splats",
            )
        meshes.append(read_mesh(workspace.splats))
    return meshes
