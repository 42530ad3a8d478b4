"""Pipeline steps 9 (occlusion mesh and splats) and 10 (ground truth): adapters to `rdc.gt`.

Step 9, `run_occlusion_mesh`, as the original's guide step 13:

1. normals of the aligned lidar (`rdc.lidar.normals`), oriented towards the
   cameras that see each point when the dense cloud's visibility is there
   (each lidar point takes the mean camera centre of its nearest reconstructed
   point), else upwards; written as `Workspace/Lidar/lidar_with_normals.ply`;
2. the lidar voxel-subsampled at `--mesh_resolution`, with the visibility of
   its nearest reconstructed point (`CreateVisFile`), as
   `Thorough/dense/fused.ply` + `fused.ply.vis` (what `delaunay_mesher` reads); with
   `--pcl_util`, pcl_util's `CreateVisFile` writes them and the mesh is made from the
   cloud it wrote (`rdc.lidar.pcl_util`);
3. the occlusion mesh: with `--colmap`, COLMAP's `delaunay_mesher` on that
   folder; otherwise a Poisson mesh of the subsampled lidar, trimmed where it
   has no lidar support (`rdc.gt.occlusion_mesh`);
4. with `--splats`, ETH3D's splats (`rdc.gt.splats`, with its corner test);
5. unless `--no_reconstruction_splats`, splats of the reconstruction's triangulated
   points (`georef_full`'s, bundle-adjusted, seen by `RECONSTRUCTION_MIN_VIEWS` images
   or more; not the dense cloud's, whose stray points in front of a surface would hide
   its lidar points) that no lidar point and no
   part of the mesh is within 2 x `--splat_threshold` of: the surfaces the
   airborne scan missed (under an arch, a pole's side) still occlude what is
   behind them (`Workspace/Lidar/reconstruction_splats.ply`).

Step 10, `run_ground_truth`, as the guide's step 15, for every video's final
model (`Raw_output/models/<WxH>/<stem>/final`) and, with `--gt_images`, the
individual pictures: depth maps in `Raw_output/ground_truth_depth/<folder>/`
and occlusion depth in `Raw_output/occlusion_depth/<folder>/` (as the original
runs ETH3D, `--write_occlusion_depth 1`), one unit (resumable) per video.
Depth is in metres: the models, the aligned lidar and the occlusion meshes live
in the reconstruction's frame, which the scale of `matrix_thorough.txt` (the
reconstruction -> lidar similarity) turns into metres before rendering.

The `.vis` image indices are taken, as in a COLMAP dense workspace, as the
positions of the images among the registered images of `Thorough/georef_full`
sorted by image id.
"""

from __future__ import annotations

import functools
import logging
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

import numpy as np
import pycolmap
from scipy.spatial import cKDTree

from rdc.dataset.io import registration_scale
from rdc.errors import RdcError
from rdc.gt.distance import MeshDistance
from rdc.gt.eth3d import Eth3d, Eth3dGroundTruth, eth3d_normals, eth3d_splats
from rdc.gt.ground_truth import (
    FrameJob,
    GroundTruthOptions,
    GroundTruthRenderer,
    build_renderer,
    create_ground_truth,
    frame_jobs,
)
from rdc.gt.mesh_io import TriangleMesh, read_mesh, write_mesh
from rdc.gt.occlusion_mesh import (
    delaunay_occlusion_mesh,
    poisson_occlusion_mesh,
    write_oriented_points,
)
from rdc.gt.splats import create_splats, reconstruction_splats
from rdc.gt.vis import Visibility, read_vis, transfer_visibility, write_vis
from rdc.layout import INDIVIDUAL_PICTURES, Layout, RawOutput, Workspace
from rdc.lidar.cloud import PointCloud, sample_rows
from rdc.lidar.filtering import voxel_means
from rdc.lidar.io import read_ply, write_ply
from rdc.lidar.normals import estimate_normals
from rdc.lidar.pcl_util import CREATE_VIS_FILE, check_programs, create_vis_file
from rdc.lidar.project_cloud import load_project_cloud
from rdc.sfm.colmap_backend import supports_delaunay_meshing
from rdc.sfm.densify import sparse_cloud
from rdc.sfm.models import poses_only_model, read_model, write_model

if TYPE_CHECKING:
    from rdc.step_options import GroundTruthStepOptions, OcclusionStepOptions
    from rdc.steps import Context, UnitTracker

logger = logging.getLogger(__name__)

FUSED = "fused.ply"
MAX_VISIBILITY_POINTS = 4_000_000
"""The reconstructed points the lidar's viewpoints and visibility come from at most, a random
sample (the CPU multi-view stereo's cloud of the small scene holds 16 million, 2.4 cm apart
in the median: their trees took about a minute, for a visibility transferred at
`--mesh_resolution`, 0.2 m)."""
RECONSTRUCTION_MIN_VIEWS = 3
"""Reconstructed points seen by fewer images are not trusted to occlude."""


# --------------------------------------------------------------------------- step 9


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


def run_occlusion_mesh(ctx: Context[OcclusionStepOptions]) -> list[Path]:
    """Step 9 (module docstring); with `--inspect_dataset`, its inspection images."""
    opts, layout = ctx.options, ctx.layout
    outputs = occlusion_mesh(layout.workspace, opts)
    if opts.inspect_dataset:
        from rdc.gt.inspection import inspect_occlusion_mesh

        meshes = occluders(
            layout.workspace, splats=opts.splats, reconstruction_splats=opts.reconstruction_splats
        )
        settings = ground_truth_settings(opts.max_occlusion_depth, opts.eth3d_splat_radius)
        inspect_occlusion_mesh(layout, meshes, settings)
    return outputs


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


def occlusion_mesh(workspace: Workspace, opts: OcclusionStepOptions) -> list[Path]:
    """Lidar normals, visibility transfer, occlusion mesh, splats (module docstring), from
    the workspace's aligned lidar and reconstruction; the paths written."""
    if opts.pcl_util is not None:
        check_programs(opts.pcl_util, CREATE_VIS_FILE)  # before any work
    eth3d = Eth3d.of(opts.eth3d) if opts.eth3d is not None else None
    cloud = load_project_cloud(workspace.aligned_mlp)
    xyz = cloud.xyz
    dense_path = workspace.georef_dense_ply
    dense_vis_path = Path(f"{dense_path}.vis")
    dense_xyz: np.ndarray | None = None
    dense_vis: Visibility | None = None
    if dense_path.exists() and dense_vis_path.exists():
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
        dense_xyz = dense_xyz.astype(np.float64)
    else:
        logger.warning(
            "no %s (+ .vis): normals oriented upwards, no visibility transfer", dense_path
        )

    viewpoints = views = None
    model = workspace.georef_full if workspace.georef_full.exists() else workspace.georef
    if dense_xyz is not None and dense_vis is not None and model.exists():
        views = mean_viewpoints(dense_vis, camera_centres(model))
        viewpoints = lidar_viewpoints(xyz, dense_xyz, views)
    logger.info("normals of %d lidar points (%s)", len(xyz), opts.normals_method.value)
    if eth3d is not None:  # ETH3D's NormalEstimator writes lidar_with_normals.ply
        normals = eth3d_normals(
            eth3d,
            workspace,
            xyz,
            viewpoints,
            method=opts.normals_method,
            radius_m=opts.normals_radius,
            neighbours=opts.normals_neighbours,
        )
    else:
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
    outputs = [workspace.lidar_with_normals]

    sub_xyz, sub_normals, _ = voxel_means(xyz, opts.mesh_resolution, normals)
    assert sub_normals is not None
    # the mesh is made from the points as fused.ply holds them (float32), whoever writes it
    sub_xyz = sub_xyz.astype(np.float32).astype(np.float64)
    sub_normals = sub_normals.astype(np.float32).astype(np.float64)
    fused = workspace.dense / FUSED
    if dense_xyz is not None and dense_vis is not None and opts.pcl_util is not None:
        # pcl_util's CreateVisFile writes fused.ply + .vis; the mesh is made from what it wrote
        sub_xyz, sub_normals = create_vis_file(
            opts.pcl_util,
            dense_path,
            pcl_util_lidar(workspace, xyz, normals, eth3d=eth3d is not None),
            fused,
            opts.mesh_resolution,
        )
        outputs += [fused, Path(f"{fused}.vis")]
    elif dense_xyz is not None and dense_vis is not None:
        sub_vis, distance = transfer_visibility(dense_xyz, dense_vis, sub_xyz)
        logger.info(
            "visibility of %d lidar points (at %g m) from %d reconstructed points, "
            "median distance %.3f m",
            len(sub_xyz),
            opts.mesh_resolution,
            len(dense_xyz),
            float(np.median(distance)),
        )
        write_oriented_points(fused, sub_xyz, sub_normals)
        write_vis(Path(f"{fused}.vis"), sub_vis)
        outputs += [fused, Path(f"{fused}.vis")]

    use_delaunay = opts.colmap is not None and supports_delaunay_meshing(opts.colmap)
    if opts.colmap is not None and not use_delaunay:
        logger.warning(
            "%s cannot run delaunay_mesher (a COLMAP built without CGAL, as Debian's): the "
            "occlusion mesh is a Poisson mesh instead",
            opts.colmap,
        )
    if use_delaunay:
        assert opts.colmap is not None
        if dense_vis is None:
            raise RdcError(
                "COLMAP's delaunay_mesher needs the dense cloud's visibility",
                path=dense_vis_path,
                fix="run step 7 (densification) first, or leave --colmap out for Poisson meshing",
            )
        mesh = delaunay_occlusion_mesh(Path(opts.colmap), workspace.dense, workspace.occlusion_mesh)
    else:
        mesh = poisson_occlusion_mesh(sub_xyz, sub_normals, opts.mesh_resolution)
        write_mesh(workspace.occlusion_mesh, mesh)
    logger.info("occlusion mesh: %d triangles", len(mesh))
    outputs.append(workspace.occlusion_mesh)

    @functools.cache
    def mesh_distance() -> MeshDistance | None:
        """The mesh's distance index, built once for both kinds of splats."""
        return MeshDistance(mesh) if len(mesh) else None

    if opts.splats:
        if eth3d is not None:  # ETH3D's SplatCreator writes splats.ply
            splats = eth3d_splats(
                eth3d, workspace, opts.splat_threshold, opts.effective_max_splat_size
            )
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
        outputs.append(workspace.splats)

    workspace.reconstruction_splats.unlink(missing_ok=True)
    if opts.reconstruction_splats:
        if not model.exists():
            logger.warning("no reconstruction %s: no reconstruction splats", model)
        else:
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
            outputs.append(workspace.reconstruction_splats)
    return outputs


# --------------------------------------------------------------------------- step 10


def ground_truth_settings(
    max_occlusion_depth: float, eth3d_splat_radius: float
) -> GroundTruthOptions:
    """The renderer's settings from `--max_occlusion_depth` and `--eth3d_splat_radius` (the
    tolerance and the boundary band)."""
    return GroundTruthOptions(
        max_occlusion_depth_m=max_occlusion_depth,
        tolerance_m=eth3d_splat_radius,
        boundary_radius_m=eth3d_splat_radius,
    )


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


def _video_models(raw: RawOutput) -> list[tuple[str, Path]]:
    """(stem, final model) of every video, from `Raw_output/models/<WxH>/<stem>/final`."""
    found = []
    if raw.models.exists():
        for resolution in sorted(p for p in raw.models.iterdir() if p.is_dir()):
            if resolution.name == INDIVIDUAL_PICTURES:
                continue
            for folder in sorted(p for p in resolution.iterdir() if p.is_dir()):
                final = raw.video_models(resolution.name, folder.name).final_model
                if final.exists():
                    found.append((folder.name, final))
    return found


def picture_folder(name: str) -> str:
    """The output folder of an individual picture: its parent folder's name, as ETH3D.

    `Individual_pictures/survey/grid/01.jpg` goes to `ground_truth_depth/grid/`, its
    model to `Raw_output/models/Individual_pictures/grid/`.
    """
    return PurePosixPath(name).parent.name


def write_picture_models(raw: RawOutput, rec: pycolmap.Reconstruction) -> list[Path]:
    """`Raw_output/models/Individual_pictures/<folder>/final` of every picture folder of `rec`.

    Each holds the folder's posed pictures (cameras and poses, no points), as a video's
    final model does, so that step 11 converts the folder as it converts a video.
    """
    grouped: dict[str, list[int]] = defaultdict(list)
    for image_id, image in rec.images.items():
        if image.has_pose and image.name.startswith(INDIVIDUAL_PICTURES + "/"):
            grouped[picture_folder(image.name)].append(image_id)
    finals = []
    for folder, ids in sorted(grouped.items()):
        final = raw.pictures_models(folder).final_model
        write_model(poses_only_model(rec, ids), final, "txt")
        finals.append(final)
    return finals


def _picture_jobs(
    layout: Layout, output_rescale: float, output_width: int | None
) -> dict[str, list[FrameJob]]:
    """Individual pictures' frames by output folder (their parent folder's name, as ETH3D)."""
    raw, workspace = layout.raw, layout.workspace
    models = sorted((raw.models / INDIVIDUAL_PICTURES).glob("*/final"))
    if not models:
        model = workspace.georef_full if workspace.georef_full.exists() else workspace.georef
        if not model.exists():
            raise RdcError(
                "--gt_images: no model of the individual pictures",
                path=workspace.georef_full,
                fix="run the photogrammetry steps first",
            )
        models = write_picture_models(raw, pycolmap.Reconstruction(model))
    grouped: dict[str, list[FrameJob]] = defaultdict(list)
    for model in models:
        jobs = frame_jobs(
            pycolmap.Reconstruction(model),
            output_rescale,
            output_width,
            include=lambda name: name.startswith(INDIVIDUAL_PICTURES + "/"),
        )
        for job in jobs:
            grouped[picture_folder(job.name)].append(job)
    return dict(grouped)


def run_ground_truth(ctx: Context[GroundTruthStepOptions]) -> list[Path]:
    """Step 10 (module docstring), a unit (resumable) per video and picture folder."""
    return ground_truth(ctx.layout, ctx.options, ctx.units())


FRAMES_PER_UNIT = 25
"""Frames in one unit of work on a cluster (`--workers`, `--scheduler`): enough that the
per-task overhead (milliseconds) is small against a frame's rendering (about 0.1 to 1 s)."""


@dataclass(frozen=True)
class FramesUnit:
    """Some frames of one video (or picture folder) to make ground truth for: what a
    worker is sent (paths, options and the frames' cameras and poses)."""

    layout: Layout
    options: GroundTruthStepOptions
    folder: str
    """The output folder's name (`<stem>`, or a picture folder's)."""
    jobs: tuple[FrameJob, ...]
    processes: int | None
    """Forked processes rendering the frames: None, one per CPU (in this process); 1 on a
    cluster, whose workers are the parallelism."""
    inspect_jobs: tuple[FrameJob, ...] = ()
    """`--inspect_dataset`: the video's frames to draw inspection images of (in the first
    unit of each video)."""


_RENDERERS: dict[tuple[object, ...], tuple[GroundTruthRenderer, float]] = {}
"""The renderer of the last workspace and settings, kept by a worker between its units."""


def _stamp(path: Path) -> tuple[str, int, int]:
    try:
        stat = path.stat()
    except OSError:
        return (str(path), -1, -1)
    return (str(path), stat.st_size, stat.st_mtime_ns)


def cached_metric_renderer(
    workspace: Workspace, opts: GroundTruthStepOptions
) -> tuple[GroundTruthRenderer, float]:
    """`metric_renderer`, built once per process for the same workspace files and
    settings: a worker builds it for its first unit and reuses it for the next ones."""
    files = (
        workspace.aligned_mlp,
        workspace.matrix_thorough,
        workspace.occlusion_mesh,
        workspace.splats,
        workspace.reconstruction_splats,
    )
    key = (
        *(_stamp(path) for path in files),
        opts.splats,
        opts.reconstruction_splats,
        opts.max_occlusion_depth,
        opts.eth3d_splat_radius,
    )
    if key not in _RENDERERS:
        _RENDERERS.clear()  # one renderer (the lidar's index) per process at a time
        _RENDERERS[key] = metric_renderer(workspace, opts)
    return _RENDERERS[key]


def ground_truth_unit(unit: FramesUnit) -> list[Path]:
    """Depth and occlusion depth of a unit's frames (a unit of work, `rdc.cluster`): each
    frame's files written atomically, the same wherever and however often it runs.

    Memory: the renderer (the lidar's point index and the occluders' ray-tracing scene,
    built once per process), plus one frame's buffers at a time per rendering process."""
    renderer, scale = cached_metric_renderer(unit.layout.workspace, unit.options)
    if unit.inspect_jobs:
        from rdc.gt.inspection import inspect_video

        metric = [replace(job, translation=job.translation * scale) for job in unit.inspect_jobs]
        inspect_video(unit.layout, unit.folder, metric, renderer)
    return write_ground_truth(
        unit.layout,
        unit.folder,
        list(unit.jobs),
        renderer=renderer,
        scale=scale,
        workers=unit.processes,
        progress=unit.processes != 1,
    )


def frame_units(
    layout: Layout,
    opts: GroundTruthStepOptions,
    folder: str,
    jobs: list[FrameJob],
    *,
    distributed: bool,
) -> list[FramesUnit]:
    """A video's frames as units: the whole video rendered by one process per CPU in this
    process; `FRAMES_PER_UNIT` frames a unit, each rendered by one process, on a cluster."""
    inspect = tuple(jobs) if opts.inspect_dataset else ()
    if not distributed:
        return [FramesUnit(layout, opts, folder, tuple(jobs), None, inspect)]
    return [
        FramesUnit(
            layout,
            opts,
            folder,
            tuple(jobs[start : start + FRAMES_PER_UNIT]),
            1,
            inspect if start == 0 else (),
        )
        for start in range(0, max(1, len(jobs)), FRAMES_PER_UNIT)
    ]


def _frames_key(unit: FramesUnit) -> str:
    """A unit's name: its folder and first and last frames."""
    if not unit.jobs:
        return unit.folder
    first, last = Path(unit.jobs[0].name).name, Path(unit.jobs[-1].name).name
    return f"{unit.folder} frames {first} to {last} ({len(unit.jobs)})"


def ground_truth(
    layout: Layout, opts: GroundTruthStepOptions, units: UnitTracker | None = None
) -> list[Path]:
    """Ground-truth and occlusion depth of every video frame (and, with `--gt_images`,
    picture) of `layout`'s models; `units` skips and records the videos done. The frames
    run on `--workers`/`--scheduler`'s cluster, or in this process; a unit that fails
    leaves its video unrecorded (redone on `--resume_work`) and the others go on; the step
    then fails naming the frames and the worker."""
    from rdc.cluster import executor_for

    raw = layout.raw
    work: list[tuple[str, list[FrameJob]]] = []
    for stem, final in _video_models(raw):
        if units is not None and units.is_done(stem):
            continue
        jobs = frame_jobs(pycolmap.Reconstruction(final), opts.output_rescale, opts.output_width)
        work.append((stem, jobs))
    if opts.gt_images:
        for folder, jobs in sorted(
            _picture_jobs(layout, opts.output_rescale, opts.output_width).items()
        ):
            if units is not None and units.is_done(f"pictures/{folder}"):
                continue
            work.append((f"pictures/{folder}", jobs))
    if not work:
        logger.info("no video (or picture folder) needs ground truth")
        return [raw.ground_truth_depth]
    if opts.eth3d is not None:  # ETH3D's GroundTruthCreator, per unit, in this process
        if opts.workers is not None or opts.scheduler is not None:
            logger.warning("--eth3d: the ground truth is made in this process, not on Dask")
        write = Eth3dGroundTruth.of(layout, Eth3d.of(opts.eth3d), opts)
        for unit, jobs in work:
            outputs = write(unit.removeprefix("pictures/"), jobs)
            if units is not None:
                units.mark_done(unit, outputs=outputs)
        return [raw.ground_truth_depth]
    executor = executor_for(opts.workers, opts.scheduler)
    planned: list[tuple[str, FramesUnit]] = []
    for unit, jobs in work:
        folder = unit.removeprefix("pictures/")
        for frames in frame_units(layout, opts, folder, jobs, distributed=executor.distributed):
            planned.append((unit, frames))
    try:
        outcomes = executor.map(
            ground_truth_unit,
            [(_frames_key(frames), frames) for _, frames in planned],
            desc="ground truth",
        )
    finally:
        _RENDERERS.clear()  # the lidar's index, in this process
    failures: dict[str, list[str]] = {}
    outputs_of: dict[str, list[Path]] = {}
    for (unit, _), outcome in zip(planned, outcomes, strict=True):
        if outcome.ok and outcome.value is not None:
            outputs_of.setdefault(unit, outcome.value[-2:])  # the depth and occlusion folders
        else:
            failures.setdefault(unit, []).append(outcome.describe_failure())
    for unit, _ in work:
        if unit not in failures and units is not None:
            units.mark_done(unit, outputs=outputs_of.get(unit, []))
    if failures:
        raise RdcError(
            "ground truth failed for "
            + "; ".join(f"{unit}: {' | '.join(why)}" for unit, why in failures.items()),
            fix="see the log; --resume_work redoes only the videos that failed",
        )
    return [raw.ground_truth_depth]


def metric_renderer(
    workspace: Workspace, opts: GroundTruthStepOptions
) -> tuple[GroundTruthRenderer, float]:
    """The renderer over the aligned lidar and the occluders, in metres, and the scale
    (reconstruction -> metres) the frames' translations are to be multiplied by.

    The models and the aligned lidar are in the reconstruction's frame; the registration's
    scale turns it into metres, so that depth maps (and the tolerances) are metric.
    """
    scale = registration_scale(
        workspace.matrix_thorough if workspace.matrix_thorough.is_file() else None
    )
    renderer = build_renderer(
        load_project_cloud(workspace.aligned_mlp).xyz * scale,
        [
            TriangleMesh(mesh.vertices * scale, mesh.faces)
            for mesh in occluders(
                workspace, splats=opts.splats, reconstruction_splats=opts.reconstruction_splats
            )
        ],
        ground_truth_settings(opts.max_occlusion_depth, opts.eth3d_splat_radius),
    )
    if scale != 1.0:
        logger.info("depth maps in metres: the reconstruction is scaled by %.6f", scale)
    return renderer, scale


def write_ground_truth(
    layout: Layout,
    folder: str,
    jobs: list[FrameJob],
    renderer: GroundTruthRenderer,
    scale: float,
    inspect: bool = False,
    workers: int | None = None,
    progress: bool = True,
) -> list[Path]:
    """Depth and occlusion depth of `jobs` (poses in the reconstruction's units) into
    `Raw_output/ground_truth_depth/<folder>/` and `occlusion_depth/<folder>/`; with
    `inspect` (`--inspect_dataset`), their inspection images first. `workers` forked
    processes render (default one per CPU); `progress`: a bar of the frames."""
    raw = layout.raw
    jobs = [replace(job, translation=job.translation * scale) for job in jobs]
    depth_dir = raw.video_depth(folder)
    occlusion_dir = raw.video_occlusion_depth(folder)
    if inspect:
        from rdc.gt.inspection import inspect_video

        inspect_video(layout, folder, jobs, renderer)
    create_ground_truth(
        jobs,
        renderer,
        depth_dir,
        occlusion_dir,
        workers=workers,
        description=folder,
        progress=progress,
    )
    return [depth_dir, occlusion_dir]
