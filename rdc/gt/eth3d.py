"""ETH3D's dataset-pipeline executables, driven when `--eth3d` points to its build folder.

Without `--eth3d`, rdc's own code does these jobs (`rdc.lidar.normals`,
`rdc.lidar.align_scans`, `rdc.gt.splats`, `rdc.gt.ground_truth`). With it, the
programs the original's guide runs are run instead, with the guide's command lines:

- step 8 (`--registration_method eth3d`): `ICPScanAligner -i <reconstruction
  + lidar>.mlp -o <aligned>.mlp --number_of_scales 5` (guide step 11, option 1);
- step 9: `NormalEstimator -i aligned.mlp -o Lidar/lidar_with_normals.ply`
  (guide step 13.1), plus `--neighbor_radius R` or `--neighbor_count K` as the
  original's wrapper passes them;
- step 9 with `--splats`: `SplatCreator --point_normal_cloud_path
  Lidar/lidar_with_normals.ply --mesh_path Lidar/occlusion_mesh.ply
  --output_path Lidar/splats.ply --distance_threshold T --max_splat_size S`
  (guide step 13.4);
- step 10: `GroundTruthCreator --scan_alignment_path aligned.mlp
  --image_base_path Raw_output/COLMAP_img_root --state_path <TEXT model>
  --output_folder_path <folder> --occlusion_mesh_path Lidar/occlusion_mesh.ply
  [--occlusion_splats_path <splats>] --max_occlusion_depth D --splat_radius R
  --write_point_cloud 0 --write_depth_maps 1 --write_occlusion_depth 1
  --compress_depth_maps 1` (guide step 15; `--splat_radius` is the original's
  `--eth3d_splat_radius`, which its wrapper passes).


The executables are looked for at the top of the `--eth3d` folder (where
ETH3D's CMake build puts them, `dataset-pipeline/build/GroundTruthCreator`)
and in its `bin/` subfolder; a missing or non-executable one is an `RdcError`
that names it and the fix.

Step 10 with ETH3D, per video (or picture folder):

- ETH3D reads a COLMAP model in TEXT form (`cameras.txt`, `images.txt`): the
  frames of the unit are written as one into a scratch folder
  (`Workspace/eth3d_ground_truth/`), their cameras rescaled by
  `--output_rescale` / `--output_width` first (as the original's
  `resize_colmap_cameras.py` does before running ETH3D), so the maps have the
  size ours have;
- ETH3D writes `<output>/ground_truth_depth/<image's parent folder>/<image
  file name>.gz` (gzip of raw float32 H x W, inf where no depth) and
  `occlusion_depth/` likewise, plus `calibration/`; each map is read back,
  checked against its camera's size and written into `Raw_output`'s layout
  (`ground_truth_depth/<folder>/`, `occlusion_depth/<folder>/`, the
  calibration into `Raw_output/calibration`, overwritten per video as in the
  original);
- units: ETH3D works in the model's units. rdc's depth maps are in metres: the
  metric options are divided by the registration's scale (that of
  `matrix_thorough.txt`) before they are handed to ETH3D
  (`--max_occlusion_depth`, `--splat_radius`) and the maps ETH3D writes are
  multiplied by it, which is exactly the rendering of the scaled scene;
- the occluders are ours: the occlusion mesh, and the splats (`--splats`) and
  reconstruction splats, merged into one PLY when there are both;
- GroundTruthCreator stops on fewer than 2 images: such a unit gets no ground
  truth (a warning).

Step 9 with ETH3D: the normals are NormalEstimator's (the original runs it on
`aligned.mlp`); its file is kept as written (SplatCreator reads it), and for
rdc's own uses (visibility file, Poisson mesh) its normals are oriented towards
the cameras (or upwards), as ours are, since NormalEstimator orients them
towards the scan's origin. Note that ETH3D's master NormalEstimator only reads
`--neighbor_count` (default 8): `--neighbor_radius` is what the original's wrapper
passes, and that build ignores it. The distances given to SplatCreator are
those rdc's own splats use (`--splat_threshold`, `--max_splat_size`).
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from rdc.dataset.io import registration_scale
from rdc.depth_maps import read_depth_map, write_depth_gz
from rdc.errors import RdcError
from rdc.external import find_built_program, run_program
from rdc.fsutil import atomic_path
from rdc.gt.ground_truth import CameraSpec, FrameJob
from rdc.gt.mesh_io import TriangleMesh, read_mesh, write_mesh
from rdc.lidar.io import read_ply
from rdc.lidar.normals import orient_normals
from rdc.options import NormalsMethod

if TYPE_CHECKING:
    from rdc.layout import Layout, Workspace
    from rdc.step_options import GroundTruthStepOptions

logger = logging.getLogger(__name__)

NORMAL_ESTIMATOR = "NormalEstimator"
ICP_SCAN_ALIGNER = "ICPScanAligner"
SPLAT_CREATOR = "SplatCreator"
GROUND_TRUTH_CREATOR = "GroundTruthCreator"
PROGRAMS = (
    NORMAL_ESTIMATOR,
    ICP_SCAN_ALIGNER,
    SPLAT_CREATOR,
    GROUND_TRUTH_CREATOR,
)
NUMBER_OF_SCALES = 5
"""ICPScanAligner's `--number_of_scales` in the original's guide."""
MIN_IMAGES = 2
"""GroundTruthCreator stops (LOG(FATAL)) on a model with fewer images."""
MAX_POINT_SHIFT_M = 0.01
"""NormalEstimator's points must be `aligned.mlp`'s, in order, within float32 rounding."""

PathLike = str | os.PathLike[str]


def _num(value: float) -> str:
    """A number as ETH3D's command lines show it (`200`, `0.1`), to 10 significant digits."""
    return format(float(value), ".10g")


def _flag(value: bool) -> str:
    return "1" if value else "0"


# --------------------------------------------------------------------------- locating


def find_program(build: PathLike, name: str) -> Path:
    """The executable `name` in the ETH3D build folder `build` (top level, else `bin/`)."""
    leave_out = "or leave --eth3d out to use rdc's own code"
    return find_built_program(
        build,
        name,
        owner="ETH3D's",
        option="--eth3d",
        folder_fix="give --eth3d the build folder of ETH3D's dataset-pipeline (e.g. "
        f"../dataset-pipeline/build/), {leave_out}",
        build_fix=f"build it (in dataset-pipeline/build: cmake .. && make {name}) and give "
        f"--eth3d that build folder, {leave_out}",
    )


@dataclass(frozen=True)
class Eth3d:
    """ETH3D's build folder (`--eth3d`): finds and runs its programs."""

    build: Path

    @classmethod
    def of(cls, build: Path | None) -> Eth3d:
        """`--eth3d`'s build folder (given: the caller checks that it is)."""
        if build is None:
            raise ValueError("Eth3d.of needs the --eth3d build folder")
        return cls(Path(build))

    def program(self, name: str) -> Path:
        return find_program(self.build, name)

    def run(self, args: Sequence[PathLike], outputs: Sequence[Path] = ()) -> None:
        """Run an argv built below; raise `RdcError` when an expected output is missing."""
        name = Path(args[0]).name
        run_program(
            args,
            fix=f"see {name}'s output in the --log file, or leave --eth3d out to use "
            "rdc's own code",
        )
        for output in outputs:
            if not output.exists():
                raise RdcError(
                    f"ETH3D's {name} succeeded but wrote nothing here",
                    path=output,
                    fix=f"see {name}'s output in the --log file",
                )

    def align_scans(
        self, mlp_in: Path, mlp_out: Path, number_of_scales: int = NUMBER_OF_SCALES
    ) -> None:
        """ICPScanAligner on `mlp_in`, its result written (atomically) as `mlp_out`."""
        exe = self.program(ICP_SCAN_ALIGNER)
        with atomic_path(mlp_out) as tmp:
            self.run(icp_scan_aligner_args(exe, mlp_in, tmp, number_of_scales), [tmp])


# --------------------------------------------------------------------------- command lines


def normal_estimator_args(
    exe: PathLike,
    scan_alignment: PathLike,
    output: PathLike,
    *,
    method: NormalsMethod = NormalsMethod.RADIUS,
    radius_m: float = 0.2,
    neighbours: int = 8,
) -> list[str]:
    """`NormalEstimator -i <mlp> -o <ply>` and the neighbourhood, as the original's wrapper."""
    args = [os.fspath(exe), "-i", os.fspath(scan_alignment), "-o", os.fspath(output)]
    if method is NormalsMethod.NEIGHBOURS:
        return [*args, "--neighbor_count", str(int(neighbours))]
    return [*args, "--neighbor_radius", _num(radius_m)]


def icp_scan_aligner_args(
    exe: PathLike, mlp_in: PathLike, mlp_out: PathLike, number_of_scales: int = NUMBER_OF_SCALES
) -> list[str]:
    """`ICPScanAligner -i <mlp> -o <mlp> --number_of_scales 5` (guide step 11, option 1)."""
    return [
        os.fspath(exe),
        "-i",
        os.fspath(mlp_in),
        "-o",
        os.fspath(mlp_out),
        "--number_of_scales",
        str(int(number_of_scales)),
    ]


def splat_creator_args(
    exe: PathLike,
    point_normal_cloud: PathLike,
    mesh: PathLike,
    output: PathLike,
    distance_threshold: float,
    max_splat_size: float,
) -> list[str]:
    """`SplatCreator` as in the guide's step 13."""
    return [
        os.fspath(exe),
        "--point_normal_cloud_path",
        os.fspath(point_normal_cloud),
        "--mesh_path",
        os.fspath(mesh),
        "--output_path",
        os.fspath(output),
        "--distance_threshold",
        _num(distance_threshold),
        "--max_splat_size",
        _num(max_splat_size),
    ]


def _scene_args(
    scan_alignment: PathLike,
    image_base: PathLike,
    state: PathLike,
    output_folder: PathLike | None,
    occlusion_mesh: PathLike | None,
    occlusion_splats: PathLike | None,
    max_occlusion_depth: float,
    splat_radius: float | None,
) -> list[str]:
    args = [
        "--scan_alignment_path",
        os.fspath(scan_alignment),
        "--image_base_path",
        os.fspath(image_base),
        "--state_path",
        os.fspath(state),
    ]
    if output_folder is not None:
        args += ["--output_folder_path", os.fspath(output_folder)]
    if occlusion_mesh is not None:
        args += ["--occlusion_mesh_path", os.fspath(occlusion_mesh)]
    if occlusion_splats is not None:
        args += ["--occlusion_splats_path", os.fspath(occlusion_splats)]
    args += ["--max_occlusion_depth", _num(max_occlusion_depth)]
    if splat_radius is not None:
        args += ["--splat_radius", _num(splat_radius)]
    return args


def ground_truth_creator_args(
    exe: PathLike,
    *,
    scan_alignment: PathLike,
    image_base: PathLike,
    state: PathLike,
    output_folder: PathLike,
    occlusion_mesh: PathLike | None,
    occlusion_splats: PathLike | None,
    max_occlusion_depth: float,
    splat_radius: float | None,
    write_point_cloud: bool = False,
    write_depth_maps: bool = True,
    write_occlusion_depth: bool = True,
    compress_depth_maps: bool = True,
) -> list[str]:
    """`GroundTruthCreator` as in the guide's step 15, plus `--splat_radius`."""
    return [
        os.fspath(exe),
        *_scene_args(
            scan_alignment,
            image_base,
            state,
            output_folder,
            occlusion_mesh,
            occlusion_splats,
            max_occlusion_depth,
            splat_radius,
        ),
        "--write_point_cloud",
        _flag(write_point_cloud),
        "--write_depth_maps",
        _flag(write_depth_maps),
        "--write_occlusion_depth",
        _flag(write_occlusion_depth),
        "--compress_depth_maps",
        _flag(compress_depth_maps),
    ]


# --------------------------------------------------------------------------- step 9


def eth3d_normals(
    eth3d: Eth3d,
    workspace: Workspace,
    xyz: np.ndarray,
    viewpoints: npt.ArrayLike | None = None,
    *,
    method: NormalsMethod,
    radius_m: float,
    neighbours: int,
) -> np.ndarray:
    """NormalEstimator on `aligned.mlp` -> `Lidar/lidar_with_normals.ply`; its normals of
    `xyz` (the project's points, in order) oriented towards `viewpoints` (else upwards)."""
    exe = eth3d.program(NORMAL_ESTIMATOR)
    with atomic_path(workspace.lidar_with_normals) as tmp:
        args = normal_estimator_args(
            exe,
            workspace.aligned_mlp,
            tmp,
            method=method,
            radius_m=radius_m,
            neighbours=neighbours,
        )
        eth3d.run(args, [tmp])
    cloud = read_ply(workspace.lidar_with_normals)
    if cloud.normals is None:
        raise RdcError(
            "NormalEstimator wrote no normals (nx, ny, nz)", path=workspace.lidar_with_normals
        )
    if cloud.xyz.shape != xyz.shape or (
        np.abs(cloud.xyz.astype(np.float64) - xyz).max() > MAX_POINT_SHIFT_M
    ):
        raise RdcError(
            f"NormalEstimator's {len(cloud.xyz)} points are not the {len(xyz)} points of "
            f"{workspace.aligned_mlp.name}, in order",
            path=workspace.lidar_with_normals,
            fix="check the ETH3D build, or leave --eth3d out to use rdc's own normals",
        )
    normals = np.array(cloud.normals, dtype=np.float32)
    unknown = ~np.isfinite(normals).all(axis=1)
    if unknown.any():
        logger.warning("NormalEstimator gave %d points no normal: taken upwards", unknown.sum())
        normals[unknown] = (0.0, 0.0, 1.0)
    return orient_normals(normals, xyz, viewpoints)


def eth3d_splats(
    eth3d: Eth3d, workspace: Workspace, splat_threshold: float, max_splat_size: float
) -> TriangleMesh:
    """SplatCreator on `lidar_with_normals.ply` and the occlusion mesh -> `Lidar/splats.ply`."""
    exe = eth3d.program(SPLAT_CREATOR)
    with atomic_path(workspace.splats) as tmp:
        args = splat_creator_args(
            exe,
            workspace.lidar_with_normals,
            workspace.occlusion_mesh,
            tmp,
            splat_threshold,
            max_splat_size,
        )
        eth3d.run(args, [tmp])
    return read_mesh(workspace.splats)


# --------------------------------------------------------------------------- step 10


def _float(value: float) -> str:
    return format(float(value), ".17g")


def write_text_state(folder: Path, jobs: Sequence[FrameJob]) -> Path:
    """`jobs` as a COLMAP TEXT model in `folder` (what ETH3D reads as `--state_path`)."""
    folder.mkdir(parents=True, exist_ok=True)
    camera_ids: dict[CameraSpec, int] = {}
    for job in jobs:
        camera_ids.setdefault(job.camera, len(camera_ids) + 1)
        if any(c.isspace() for c in job.name):
            raise RdcError(
                f"the image name {job.name!r} holds a space, which ETH3D cannot read",
                fix="rename the image (its folder) without spaces, or leave --eth3d out",
            )
    cameras = ["# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"]
    for spec, camera_id in camera_ids.items():
        params = " ".join(_float(p) for p in spec.params)
        cameras.append(f"{camera_id} {spec.model} {spec.width} {spec.height} {params}")
    images = ["# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME", "# POINTS2D[]"]
    for image_id, job in enumerate(jobs, start=1):
        qx, qy, qz, qw = Rotation.from_matrix(job.rotation).as_quat()
        pose = " ".join(_float(v) for v in (qw, qx, qy, qz, *job.translation))
        images += [f"{image_id} {pose} {camera_ids[job.camera]} {job.name}", ""]
    (folder / "cameras.txt").write_text("\n".join(cameras) + "\n")
    (folder / "images.txt").write_text("\n".join(images) + "\n")
    (folder / "points3D.txt").write_text("# POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n")
    return folder


def occlusion_splats(
    workspace: Workspace, scratch: Path, *, splats: bool, reconstruction_splats: bool
) -> Path | None:
    """The splats ETH3D is to occlude with (`--splats`, reconstruction splats), as one PLY."""
    paths = []
    if reconstruction_splats and workspace.reconstruction_splats.exists():
        paths.append(workspace.reconstruction_splats)
    if splats:
        if not workspace.splats.exists():
            raise RdcError(
                "--splats is set but there are no splats",
                path=workspace.splats,
                fix="run step 9 again with --splats",
            )
        paths.append(workspace.splats)
    if len(paths) <= 1:
        return paths[0] if paths else None
    meshes = [read_mesh(path) for path in paths]
    offsets = np.cumsum([0] + [len(mesh.vertices) for mesh in meshes[:-1]])
    merged = TriangleMesh(
        np.concatenate([mesh.vertices for mesh in meshes]),
        np.concatenate([mesh.faces + offset for mesh, offset in zip(meshes, offsets, strict=True)]),
    )
    return write_mesh(scratch / "occlusion_splats.ply", merged)


@dataclass(frozen=True)
class Eth3dGroundTruth:
    """Step 10 for one unit at a time with GroundTruthCreator (module docstring)."""

    layout: Layout
    eth3d: Eth3d
    max_occlusion_depth_m: float
    splat_radius_m: float
    scale: float
    """Reconstruction units -> metres (the registration's scale)."""
    scratch: Path
    splats: Path | None

    @classmethod
    def of(cls, layout: Layout, eth3d: Eth3d, options: GroundTruthStepOptions) -> Eth3dGroundTruth:
        workspace = layout.workspace
        eth3d.program(GROUND_TRUTH_CREATOR)  # fails before any work when it is missing
        for needed, step in ((workspace.aligned_mlp, 8), (workspace.occlusion_mesh, 9)):
            if not needed.is_file():
                raise RdcError("missing", path=needed, fix=f"run step {step} first")
        scale = registration_scale(
            workspace.matrix_thorough if workspace.matrix_thorough.is_file() else None
        )
        scratch = workspace.eth3d_scratch
        if scratch.exists():
            shutil.rmtree(scratch)
        scratch.mkdir(parents=True)
        if scale != 1.0:
            logger.info("ETH3D works in the model's units: its depth maps are scaled by %g", scale)
        splats = occlusion_splats(
            workspace,
            scratch,
            splats=options.splats,
            reconstruction_splats=options.reconstruction_splats,
        )
        return cls(
            layout,
            eth3d,
            options.max_occlusion_depth,
            options.eth3d_splat_radius,
            scale,
            scratch,
            splats,
        )

    def arguments(self, state: Path, output: Path) -> list[str]:
        layout = self.layout
        return ground_truth_creator_args(
            self.eth3d.program(GROUND_TRUTH_CREATOR),
            scan_alignment=layout.workspace.aligned_mlp,
            image_base=layout.raw.colmap_img_root,
            state=state,
            output_folder=output,
            occlusion_mesh=layout.workspace.occlusion_mesh,
            occlusion_splats=self.splats,
            max_occlusion_depth=self.max_occlusion_depth_m / self.scale,
            splat_radius=self.splat_radius_m / self.scale,
        )

    def __call__(self, folder: str, jobs: list[FrameJob]) -> list[Path]:
        """Depth and occlusion depth of `jobs` into `Raw_output`'s `<folder>/` (metres)."""
        raw = self.layout.raw
        if len(jobs) < MIN_IMAGES:
            logger.warning(
                "%s: %d image(s), ETH3D's GroundTruthCreator needs %d or more: no ground truth",
                folder,
                len(jobs),
                MIN_IMAGES,
            )
            return []
        names = [job.file_name for job in jobs]
        if len(set(names)) != len(names):
            raise RdcError(
                f"{len(names) - len(set(names))} images share a file name: their maps "
                "would collide",
                path=raw.video_depth(folder),
                fix="give each image of a folder a unique file name",
            )
        unit = self.scratch / "unit"
        if unit.exists():
            shutil.rmtree(unit)
        state = write_text_state(unit / "state", jobs)
        output = unit / "output"
        logger.info("%s: ETH3D's GroundTruthCreator on %d frames", folder, len(jobs))
        self.eth3d.run(self.arguments(state, output))
        depth_dir, occlusion_dir = raw.video_depth(folder), raw.video_occlusion_depth(folder)
        for kind, target in (("ground_truth_depth", depth_dir), ("occlusion_depth", occlusion_dir)):
            target.mkdir(parents=True, exist_ok=True)
            for job in jobs:
                # ETH3D: <output>/<kind>/<the image's parent folder name>/<file name>.gz
                source = output / kind / PurePosixPath(job.name).parent.name / job.file_name
                if not source.is_file():
                    raise RdcError(
                        f"GroundTruthCreator wrote no {kind} map for {job.name}",
                        path=source,
                        fix="see GroundTruthCreator's output in the --log file",
                    )
                depth = read_depth_map(source, job.camera.width, job.camera.height)
                write_depth_gz(target / job.file_name, depth * np.float32(self.scale))
        calibration = output / "calibration"
        if calibration.is_dir():
            if raw.calibration.exists():
                shutil.rmtree(raw.calibration)
            raw.calibration.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(calibration, raw.calibration)
        shutil.rmtree(unit)
        return [depth_dir, occlusion_dir]
